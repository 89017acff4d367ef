"""Hidden-test phases: no scored future is recoverable from what is served; halves; the served export; seeds."""

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from realim.benchmark.hidden import (
    MIN_SECRET_SEED,
    Half,
    export_hidden_inputs,
    hidden_index,
    hidden_mask,
    hidden_rule,
    hidden_truth,
    new_salt,
    regenerable_truth,
    restrict_prediction,
    score_halves,
    split_halves,
)
from realim.benchmark.prediction import read_prediction, write_prediction
from realim.benchmark.protocol import HiddenSpec, Protocol, load_protocol, protocol_from_json
from realim.benchmark.score import load_truth, score_prediction
from realim.benchmark.windows import WindowIndex, resample_track, split_index, window_starts
from realim.cli import cli
from realim.errors import ProtocolError
from realim.format.dataset import DatasetReader, Split, open_dataset
from realim.format.sequence import HumanTrack
from realim.format.skeleton import ROOT
from realim.io import read_npz
from realim.models.baselines import predict_baseline
from realim.sim.secret import secret_seed, synth_secret
from realim.sim.synth import SynthConfig

V1 = load_protocol("realim-v1")
SERVED_ARRAYS = {"window_id", "history_map", "history_actor", "T_map_actor", "local_map", "interpolated", "metadata"}


def served_frames(export: dict[str, np.ndarray], history: int) -> dict[tuple[str, int], np.ndarray]:
    """Everything an attacker holds: (sequence, grid frame) -> served joints, from every history of the export.

    The frame of history step k of window "<seq>.<start>" is start + k, the time stamp start/rate + k/rate on the
    sequence's grid, which the window id gives away.
    """
    out: dict[tuple[str, int], np.ndarray] = {}
    for wid, hist in zip(export["window_id"], export["history_map"], strict=True):
        seq, start = str(wid).rsplit(".", 1)
        for k in range(history):
            out[(seq, int(start) + k)] = hist[k]
    return out


def rebuilt_future_frames(export: dict[str, np.ndarray], index: WindowIndex, truth_future: np.ndarray) -> int:
    """How many scored future frames the served histories give back, matched by sequence and time stamp, or by
    value (an exact copy of a future root anywhere in any served history)."""
    served = served_frames(export, V1.history)
    served_roots = {tuple(j[ROOT].tolist()) for j in served.values()}
    rebuilt = 0
    for w, wid in enumerate(index.window_ids()):
        seq, start = str(wid).rsplit(".", 1)
        for k in range(V1.future):
            frame = int(start) + V1.history + k
            by_time = (seq, frame) in served and np.allclose(served[(seq, frame)], truth_future[w, k], equal_nan=True)
            by_value = tuple(truth_future[w, k, ROOT].tolist()) in served_roots
            rebuilt += int(by_time or by_value)
    return rebuilt


@pytest.fixture(scope="module")
def every_sequence(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> str:
    """A split file whose test set holds all four sequences of the simulated dataset (two actors)."""
    path = tmp_path_factory.mktemp("split") / "all.json"
    ids = tuple(open_dataset(sim_dataset).sequence_ids)
    path.write_text(json.dumps(Split("all", {"test": ids}).to_json()))
    return str(path)


def test_the_attack_rebuilds_the_futures_of_stride_one_windows(
    sim_dataset: Path, every_sequence: str, tmp_path: Path
) -> None:
    """The attack can fail: served stride-1 histories hold nearly every future of the same windows."""
    naive = tmp_path / "naive.npz"
    args = ["windows", "--dataset", str(sim_dataset), "--split", every_sequence, "-o", str(naive)]
    assert CliRunner().invoke(cli, args).exit_code == 0
    full = load_truth(open_dataset(sim_dataset), every_sequence, "test", V1)
    assert rebuilt_future_frames(read_npz(naive), full.index, full.future) > 0.9 * full.future.shape[0] * V1.future


@pytest.mark.parametrize("guard_s", [0.0, None])  # the weakest rule, and the shipped one
def test_no_scored_future_is_rebuilt_from_the_hidden_export(
    sim_dataset: Path, every_sequence: str, tmp_path: Path, guard_s: float | None
) -> None:
    ds = open_dataset(sim_dataset)
    protocol = V1 if guard_s is None else replace(V1, hidden=HiddenSpec(guard_s=guard_s))
    truth = hidden_truth(ds, every_sequence, "test", protocol)
    assert len(truth.index) >= (12 if guard_s == 0.0 else 4)
    hidden = tmp_path / "hidden.npz"
    assert export_hidden_inputs(ds, every_sequence, "test", protocol, hidden) == len(truth.index)
    assert rebuilt_future_frames(read_npz(hidden), truth.index, truth.future) == 0


def source_support(human: HumanTrack, t_s: float) -> tuple[float, float]:
    """Independently of the windows module: the observed source stamps a grid frame at t_s depends on (its
    neighbouring source frames, widened through runs the converter filled in)."""
    t = human.t
    exact = np.flatnonzero(np.abs(t - t_s) < 1e-6)
    if exact.size:
        lo = hi = int(exact[0])
    else:
        hi = int(np.searchsorted(t, t_s))
        lo = hi - 1
    while lo > 0 and human.interpolated[lo]:
        lo -= 1
    while hi < t.size - 1 and human.interpolated[hi]:
        hi += 1
    return float(t[lo]), float(t[hi])


def assert_no_served_history_near_a_scored_future(human: HumanTrack, index: WindowIndex, guard_s: float) -> None:
    """Every served history either ends before a scored future begins (its own, earlier ones) or starts more than
    guard_s after that future's last source sample."""
    grid = index.tracks[0].t
    for a in index.starts[0]:
        fut_lo = source_support(human, grid[a + V1.history])[0]
        fut_hi = source_support(human, grid[a + V1.window - 1])[1]
        for b in index.starts[0]:
            hist = [source_support(human, grid[b + k]) for k in range(V1.history)]
            if b <= a:
                assert hist[-1][1] <= fut_lo + 1e-9 or b == a
            else:
                assert hist[0][0] > fut_hi + guard_s, (a, b)


def walking_track(t: np.ndarray, interpolated: np.ndarray | None = None) -> HumanTrack:
    """A person walking a smooth curve; `interpolated` marks frames the converter filled in."""
    joints = np.zeros((t.size, 18, 3), np.float32)
    rel = t - t[0]
    joints[:, :, 0] = (np.cos(0.3 * rel) * 5)[:, None] + np.arange(18) * 0.01
    joints[:, :, 1] = (np.sin(0.3 * rel) * 5)[:, None]
    joints[:, :, 2] = 0.9
    flags = np.zeros(t.size, bool) if interpolated is None else interpolated
    return HumanTrack(t=t, joints_map=joints, conf=np.ones((t.size, 18), np.float32), interpolated=flags)


def one_sequence_index(human: HumanTrack, protocol: Protocol) -> WindowIndex:
    track = resample_track(human, protocol.rate_hz, protocol.max_interpolated_s)
    starts = window_starts(track.valid, protocol.window, protocol.stride)
    return WindowIndex(protocol, ("s",), (track,), (starts,), np.array([0, starts.size], dtype=np.int64))


T0 = 1_700_000_000.0


@pytest.mark.parametrize("guard_s", [0.0, 3.0])
def test_rule_holds_across_bridged_gaps_and_converter_filled_frames(guard_s: float) -> None:
    t = T0 + np.arange(0, 60, 1 / 30)
    # a 0.3 s hole (bridged: the grid frames in it blend the frames around it) right where a future of a
    # stride-30 window ends and the next one's history begins (grid frames 29 and 30 at 5.8 and 6.0 s)
    keep = ~((t > T0 + 5.75) & (t < T0 + 6.05))
    # and a run the converter filled in (flagged) across the next such boundary (frames 59/60 at 11.8/12.0 s)
    filled = (t > T0 + 11.7) & (t < T0 + 12.1)
    human = walking_track(t[keep], filled[keep])
    protocol = replace(V1, hidden=HiddenSpec(guard_s=guard_s))
    index = one_sequence_index(human, protocol)
    kept = index.subset(hidden_mask(index, ["actor"]))
    assert len(kept) >= 3
    assert_no_served_history_near_a_scored_future(human, kept, guard_s)
    # a plain grid rule (windows history + future apart) breaks at both places: the check above can fail
    naive = index.subset(index.starts[0] % V1.window == 0)
    with pytest.raises(AssertionError):
        assert_no_served_history_near_a_scored_future(human, naive, 0.0)


def test_guard_spaces_windows_and_a_growing_sequence_keeps_its_windows() -> None:
    human = walking_track(T0 + 0.013 + np.arange(0, 120, 1 / 30))
    for guard_s, spacing in ((0.0, 30), (3.0, 45)):
        protocol = replace(V1, hidden=HiddenSpec(guard_s=guard_s))
        index = one_sequence_index(human, protocol)
        starts = index.starts[0][hidden_mask(index, ["a"])]
        # 30 Hz stamps off the 5 Hz grid: neighbouring grid frames share no source frame, so guard 0 spaces the
        # windows H + F apart; a 3 s guard needs 15 frames more (3.2 s less a source step is the first > 3 s)
        assert set(np.diff(starts).tolist()) == {spacing}
        shorter = one_sequence_index(replace(human, t=human.t[:2000], joints_map=human.joints_map[:2000],
                                             conf=human.conf[:2000], interpolated=human.interpolated[:2000]),
                                     protocol)  # fmt: skip
        short_starts = shorter.starts[0][hidden_mask(shorter, ["a"])]
        assert starts[: short_starts.size].tolist() == short_starts.tolist()


def test_one_time_line_per_actor() -> None:
    """A recording cut in two sequences of one actor: the rule runs across the cut, not per sequence."""
    human = walking_track(T0 + np.arange(0, 40, 1 / 30))
    cut = int(np.searchsorted(human.t, T0 + 20.1))
    halves = [replace(human, t=human.t[s], joints_map=human.joints_map[s], conf=human.conf[s],
                      interpolated=human.interpolated[s]) for s in (slice(0, cut), slice(cut, None))]  # fmt: skip
    tracks = [resample_track(h, V1.rate_hz, V1.max_interpolated_s) for h in halves]
    starts = tuple(window_starts(tr.valid, V1.window, V1.stride) for tr in tracks)
    offsets = np.array([0, starts[0].size, starts[0].size + starts[1].size], dtype=np.int64)
    index = WindowIndex(V1, ("a1", "a2"), tuple(tracks), starts, offsets)
    first, last = [], []
    for actors in (["same", "same"], ["one", "other"]):
        keep = hidden_mask(index, actors)
        kept = index.subset(keep)
        first.append(kept.tracks[1].support_s[kept.starts[1][0], 0])
        last.append(kept.tracks[0].support_s[kept.starts[0][-1] + V1.window - 1, 1])
    assert first[0] > last[0] + V1.hidden.guard_s  # type: ignore[union-attr]
    assert first[1] <= last[1] + V1.hidden.guard_s  # type: ignore[union-attr]  # separate actors: no guard needed


def allowed(rows: list[int], first: np.ndarray, last: np.ndarray, guard_s: float) -> bool:
    """Whether windows may be kept together: of any two, the later-ending one's history starts more than guard_s
    after the other's future ends."""
    ordered = sorted(rows, key=lambda r: last[r])
    return all(first[b] > last[a] + guard_s for i, a in enumerate(ordered) for b in ordered[i + 1 :])


def test_the_rule_keeps_the_most_windows_possible() -> None:
    """Against brute force over every subset: two sequences of one actor overlapping in time, random supports."""
    tiny = protocol_from_json(doc(history=2, future=1, hidden={"guard_s": 0.5},
                                  actor_frame={"origin": "root_last_history",
                                               "heading": {"method": "displacement", "from_frame": -2, "to_frame": -1}},
                                  horizons=[{"label": "x", "frames": [0]}], means=[]))  # fmt: skip
    rng = np.random.default_rng(7)
    for _ in range(40):
        tracks, starts = [], []
        for offset in (0.0, rng.uniform(0, 2)):
            stamps = offset + np.cumsum(rng.uniform(0.05, 0.6, size=8))
            support = np.stack([stamps - rng.uniform(0, 0.1, 8), stamps + rng.exponential(0.4, 8)], axis=-1)
            support = np.maximum.accumulate(support, axis=0)
            tracks.append(replace(resample_track(walking_track(T0 + np.arange(0, 2, 0.2)), 5.0, 0.4),
                                  support_s=support))  # fmt: skip
            starts.append(np.arange(6))
        index = WindowIndex(tiny, ("p", "q"), tuple(tracks), tuple(starts), np.array([0, 6, 12]))
        first = np.concatenate([t.support_s[st, 0] for t, st in zip(tracks, starts, strict=True)])
        last = np.concatenate([t.support_s[st + 2, 1] for t, st in zip(tracks, starts, strict=True)])
        subsets = ([r for r in range(12) if m >> r & 1] for m in range(1 << 12))
        best = max(len(rows) for rows in subsets if allowed(rows, first, last, 0.5))
        keep = hidden_mask(index, ["one", "one"])
        assert allowed(np.flatnonzero(keep).tolist(), first, last, 0.5) and int(keep.sum()) == best


def test_hidden_export_serves_inputs_only(sim_dataset: Path, tmp_path: Path) -> None:
    ds = open_dataset(sim_dataset)
    out = tmp_path / "hidden.npz"
    result = CliRunner().invoke(cli, ["windows", "--dataset", str(sim_dataset), "--hidden", "-o", str(out)])
    assert result.exit_code == 0, result.output
    a = read_npz(out)
    assert set(a) == SERVED_ARRAYS  # no future of any kind
    meta = json.loads(str(a["metadata"]))
    assert meta["futures"] == "withheld" and meta["windows"] == {"rule": "hidden", "guard_s": V1.hidden.guard_s}  # type: ignore[union-attr]
    truth = hidden_truth(ds, "default", "test", V1)
    assert a["window_id"].tolist() == truth.index.window_ids().tolist()
    assert a["window_id"].tolist() == hidden_index(ds, "default", "test", V1).window_ids().tolist()
    assert np.array_equal(a["history_map"], truth.history)
    assert set(a["window_id"]) <= set(split_index(ds, "default", "test", V1).window_ids())
    again = CliRunner().invoke(cli, ["windows", "--dataset", str(sim_dataset), "--hidden", "-o", str(out)])
    assert again.exit_code == 2 and "exists already" in again.stderr


def doc(**changes: Any) -> dict[str, Any]:
    base = json.loads(Path(__file__).parents[2].joinpath("realim/benchmark/protocols/realim-v1.json").read_text())
    base.update(changes)
    return base


@pytest.mark.parametrize(
    ("hidden", "match"),
    [
        ({"guard_s": -1}, r"hidden.guard_s: -1 is less than the minimum of 0"),
        ({"guard_s": "3"}, r"hidden.guard_s: '3' is not of type 'number'"),
        ({}, r"hidden: 'guard_s' is a required property"),
        ({"guard_s": 3, "stride": 45}, r"hidden: Additional properties are not allowed"),
    ],
)
def test_bad_hidden_rules_are_one_line_protocol_errors(hidden: dict[str, Any], match: str) -> None:
    with pytest.raises(ProtocolError, match=match) as err:
        protocol_from_json(doc(hidden=hidden), where="p.json")
    assert "\n" not in str(err.value)


def test_the_hidden_rule_leaves_the_protocol_hash_alone() -> None:
    """Checkpoints and prediction files made before the rule existed keep matching their protocol."""
    plain = doc()
    del plain["hidden"]
    hashes = {protocol_from_json(d).sha256 for d in (plain, doc(), doc(hidden={"guard_s": 0.0}))}
    assert hashes == {"4ed1b642ddf434b9547ef348bdb70c225a9bf9e6be06af882617ae53bb8ea1bf"}  # realim-v1 before it
    assert protocol_from_json(doc(stride=2)).sha256 not in hashes


def test_protocol_without_a_hidden_rule(sim_dataset: Path, tmp_path: Path) -> None:
    plain = doc()
    del plain["hidden"]
    protocol = protocol_from_json(plain)
    assert protocol.hidden is None and V1.hidden == HiddenSpec(guard_s=V1.hidden.guard_s)  # type: ignore[union-attr]
    with pytest.raises(ProtocolError, match=r"defines no hidden-phase rule; add \"hidden\""):
        hidden_rule(protocol)
    path = tmp_path / "plain.json"
    path.write_text(json.dumps(plain))
    result = CliRunner().invoke(cli, ["windows", "--dataset", str(sim_dataset), "--protocol", str(path), "--hidden",
                                      "-o", str(tmp_path / "x.npz")])  # fmt: skip
    assert result.exit_code == 2 and "defines no hidden-phase rule" in result.stderr
    assert result.stderr.count("\n") == 1 and not (tmp_path / "x.npz").exists()


IDS = [f"h{b}_f1_seq{n}" for b in range(6) for n in range(1, 5)]


def test_halves_are_by_whole_sequence_deterministic_and_salted() -> None:
    halves = split_halves(IDS, "site-salt")
    assert sorted(halves.public + halves.private) == sorted(IDS) and not set(halves.public) & set(halves.private)
    assert split_halves(list(reversed(IDS)), "site-salt") == halves  # order of the input does not matter
    assert split_halves(IDS, b"site-salt") == halves
    others = {split_halves(IDS, salt).public for salt in ("a", "b", "c", new_salt())}
    assert len(others) == 4 and halves.public not in others  # the salt, not the ids, decides
    assert 6 <= len(halves.public) <= 18
    grown = split_halves([*IDS, "hz_f1_seq1", "hz_f1_seq2"], "site-salt")
    assert all(grown.half_of(s) is halves.half_of(s) for s in IDS)  # adding sequences moves no other
    assert halves.of(Half.PRIVATE) == halves.private
    with pytest.raises(ProtocolError, match="in neither half"):
        halves.half_of("nope")


def test_both_halves_non_empty_from_two_sequences() -> None:
    for k in range(200):
        halves = split_halves(["a", "b"], f"salt-{k}")
        assert len(halves.public) == len(halves.private) == 1
    assert split_halves(["only"], "s").private in ((), ("only",))
    for salt in (f"s{k}" for k in range(50)):
        three = split_halves(["a", "b", "c"], salt, public_share=0.01)
        assert three.public and three.private


@pytest.mark.parametrize(
    ("salt", "share", "ids", "match"),
    [
        ("", 0.5, IDS, "non-empty site salt"),
        ("s", 0.0, IDS, r"public_share 0.0 is outside \(0, 1\)"),
        ("s", 1.0, IDS, r"public_share 1.0 is outside"),
        ("s", 0.5, ["a", "a", "b"], r"sequence ids repeat \(\['a'\]\)"),
    ],
)
def test_bad_halves(salt: str, share: float, ids: list[str], match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        split_halves(ids, salt, public_share=share)


def split_of(dataset: Path, tmp_path: Path, ids: tuple[str, ...]) -> str:
    path = tmp_path / f"split-{len(ids)}-{ids[0]}.json"
    path.write_text(json.dumps(Split("half", {"test": ids}).to_json()))
    return str(path)


def test_scored_halves_equal_scoring_each_half_alone(sim_dataset: Path, every_sequence: str, tmp_path: Path) -> None:
    ds = open_dataset(sim_dataset)
    truth = hidden_truth(ds, every_sequence, "test", V1)
    whole = predict_baseline("cv", ds, every_sequence, "test", V1)  # a hosted baseline: every window ...
    pred_file = tmp_path / "cv-hidden.npz"
    write_prediction(pred_file, restrict_prediction(whole, truth.index.window_ids()))  # ... cut to the phase's
    pred = read_prediction(pred_file, protocol=V1, expected_ids=truth.index.window_ids(), split=every_sequence,
                           set_name="test")  # fmt: skip
    halves = split_halves(truth.index.sequence_ids, "salt")
    scores = score_halves(pred, truth, V1, halves, bootstrap_rounds=50)
    for half in Half:
        record = scores[half]
        assert record is not None and set(record["per_sequence"]) == set(halves.of(half))
        alone = hidden_truth(ds, split_of(sim_dataset, tmp_path, halves.of(half)), "test", V1)
        expected = score_prediction(restrict_prediction(pred, alone.index.window_ids()), alone, V1,
                                    bootstrap_rounds=50)  # fmt: skip
        assert record["windows"] == len(alone.index) and record["path_mm"] == expected["path_mm"]
        assert record["ci95"] == expected["ci95"] and record["per_building"] == expected["per_building"]
    assert scores[Half.PUBLIC]["windows"] + scores[Half.PRIVATE]["windows"] == len(truth.index)  # type: ignore[index]
    with pytest.raises(ProtocolError, match=r"lacks 1 of the"):
        restrict_prediction(restrict_prediction(whole, truth.index.window_ids()[1:]), truth.index.window_ids())


def test_secret_seed_datasets_are_not_regenerable(sim_dataset: Path, tmp_path: Path) -> None:
    public = open_dataset(sim_dataset)
    reason = regenerable_truth(public)
    assert reason is not None and "seed 3" in reason and "--secret-seed" in reason
    config = SynthConfig(buildings=1, sequences_per_building=1, minutes=0.2, actors=1)
    seeds = [synth_secret(tmp_path / f"s{k}", config) for k in range(2)]
    assert seeds[0] != seeds[1] and min(seeds) >= 2**127 > MIN_SECRET_SEED
    secret: list[DatasetReader] = [open_dataset(tmp_path / f"s{k}") for k in range(2)]
    assert all(regenerable_truth(d) is None for d in secret)
    tracks = [next(iter(d.sequences())).human.joints_map for d in secret]
    assert not np.allclose(tracks[0], tracks[1])  # another seed, another walk
    assert secret[0].manifest["source"]["seed"] == seeds[0]  # recorded, so the folder stays on the server
    assert secret_seed() != secret_seed()

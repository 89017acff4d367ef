from pathlib import Path

import numpy as np
import pytest

from realim.benchmark.protocol import load_protocol
from realim.benchmark.windows import (
    actor_frames,
    actor_yaw,
    build_index,
    load_resampled,
    resample_track,
    split_index,
    to_actor,
    to_map,
    window_starts,
)
from realim.errors import ProtocolError
from realim.format.dataset import open_dataset
from realim.format.sequence import HumanTrack
from realim.format.skeleton import ROOT, Joint
from realim.geometry import rot_z
from realim.typing import NDArrayF64

V1 = load_protocol("realim-v1")


def linear_track(t_s: NDArrayF64, velocity: tuple[float, float, float] = (1.0, 0.5, 0.0)) -> HumanTrack:
    """Every joint moving at a constant velocity (m/s, map frame), so linear interpolation is exact.

    Args:
        t_s: (T,) stamps, seconds.
        velocity: the joints' velocity, m/s in the map frame.
    """
    base = np.random.default_rng(0).normal(size=(18, 3))
    joints = base[None] + (t_s - t_s[0])[:, None, None] * np.array(velocity)
    return HumanTrack(t=t_s, joints_map=joints.astype(np.float32), conf=np.ones((t_s.size, 18), np.float32),
                      interpolated=np.zeros(t_s.size, bool))  # fmt: skip


def test_resample_onto_absolute_multiples_and_exact_on_linear_motion() -> None:
    t = 1_700_000_000.013 + np.arange(0, 20, 1 / 30)
    track = resample_track(linear_track(t), 5.0, 0.4)
    assert np.allclose(track.t * 5, np.round(track.t * 5))  # multiples of 0.2 s since the epoch
    assert track.t[0] >= t[0] and track.t[-1] <= t[-1] and track.t[1] - track.t[0] == pytest.approx(0.2)
    expected = linear_track(track.t).joints_map + (track.t[0] - t[0]) * np.array([1.0, 0.5, 0.0], np.float32)
    assert np.allclose(track.joints_map, expected, atol=2e-5)
    assert track.valid.all() and not track.interpolated.any()


def test_short_gaps_are_bridged_and_flagged_long_gaps_break_windows() -> None:
    t = 1_700_000_000.0 + np.arange(0, 30, 1 / 30)
    keep = np.ones(t.size, bool)
    keep[(t > t[0] + 5.0) & (t < t[0] + 5.3)] = False  # 0.3 s hole: bridged
    keep[(t > t[0] + 15.0) & (t < t[0] + 15.6)] = False  # 0.6 s hole: not bridged
    track = resample_track(linear_track(t[keep]), 5.0, 0.4)
    rel = track.t - t[0]
    assert track.interpolated[(rel > 5.0) & (rel < 5.3)].all() and track.valid[(rel > 5.0) & (rel < 5.3)].all()
    assert not track.valid[(rel > 15.05) & (rel < 15.55)].any()
    starts = window_starts(track.valid, V1.window, V1.stride)
    covered = np.zeros(track.t.size, bool)
    for s in starts:
        covered[s : s + V1.window] = True
    assert not covered[~track.valid].any()


def test_window_starts_match_brute_force() -> None:
    valid = np.random.default_rng(1).random(400) > 0.02
    for length, stride in ((30, 1), (20, 3)):
        brute = [s for s in range(valid.size - length + 1) if valid[s : s + length].all() and s % stride == 0]
        assert window_starts(valid, length, stride).tolist() == brute


def history_towards(yaw: float, speed: float) -> NDArrayF64:
    """One window of history walking straight along `yaw`, hips set for facing along it."""
    steps = np.arange(15)[:, None] * 0.2 * speed
    direction = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    h = np.zeros((1, 15, 18, 3))
    h[0, :, ROOT] = steps * direction + [3.0, -2.0, 0.9]
    left = rot_z(yaw) @ np.array([0.0, 0.1, 0.0])
    h[0, :, Joint.LEFT_HIP] = h[0, :, ROOT] + left
    h[0, :, Joint.RIGHT_HIP] = h[0, :, ROOT] - left
    return h


def test_actor_frame_heading_origin_and_fallback() -> None:
    walking = history_towards(0.7, 1.2)
    assert actor_yaw(walking, V1)[0] == pytest.approx(0.7)
    T = actor_frames(walking, V1)[0]
    assert np.allclose(T[:3, 3], walking[0, -1, ROOT]) and np.allclose(T[:3, 2], [0, 0, 1])
    standing = history_towards(-2.0, 0.0)  # no displacement: heading from the hips
    assert actor_yaw(standing, V1)[0] == pytest.approx(-2.0)
    path_only = standing.copy()
    path_only[:, :, Joint.LEFT_HIP] = np.nan
    assert actor_yaw(path_only, V1)[0] == pytest.approx(0.0)  # nothing to go by: map x


def test_actor_frame_round_trip_and_heading_along_x() -> None:
    h = np.concatenate([history_towards(1.1, 1.0), history_towards(-2.5, 0.8)])
    T = actor_frames(h, V1)
    local = to_actor(h, T)
    assert np.allclose(local[:, -1, ROOT], 0.0, atol=1e-5)
    assert np.allclose(local[:, 0, ROOT, 1], 0.0, atol=1e-5) and (local[:, 0, ROOT, 0] < 0).all()
    assert np.allclose(to_map(local, T), h, atol=1e-5)


def test_index_over_a_dataset(sim_dataset: Path) -> None:
    ds = open_dataset(sim_dataset)
    readers = list(ds.sequences())
    index = build_index(readers, V1, cache=False)
    per_seq = [window_starts(resample_track(r.human, 5.0, 0.4).valid, 30, 1).size for r in readers]
    assert len(index) == sum(per_seq) > 0
    ids = index.window_ids()
    assert len(set(ids)) == len(ids)
    seq, start = index.locate(np.array([0, len(index) - 1]))
    assert ids[0] == f"{index.sequence_ids[seq[0]]}.{start[0]}" and seq[-1] == len(readers) - 1
    windows, flags = index.joints(np.array([5]))
    s, st = index.locate(np.array([5]))
    assert np.array_equal(windows[0], index.tracks[s[0]].joints_map[st[0] : st[0] + 30]) and not flags[0]
    with pytest.raises(IndexError):
        index.locate(np.array([len(index)]))


def test_cache_returns_the_same_track_and_survives_damage(
    sim_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("REALIM_CACHE", str(tmp_path))
    reader = next(open_dataset(sim_dataset).sequences())
    fresh = load_resampled(reader, V1)
    (entry,) = (tmp_path / "tracks").iterdir()
    cached = load_resampled(reader, V1)
    assert np.array_equal(fresh.joints_map, cached.joints_map) and np.array_equal(fresh.t, cached.t)
    entry.write_bytes(b"PK\x03\x04 damaged")
    again = load_resampled(reader, V1)
    assert np.array_equal(again.joints_map, fresh.joints_map)
    other = load_resampled(reader, load_protocol("paper"))  # same rate and gaps: same key
    assert np.array_equal(other.t, fresh.t)


def test_split_index_refuses_an_unknown_set(sim_dataset: Path) -> None:
    with pytest.raises(ProtocolError, match="has no set 'nope'"):
        split_index(open_dataset(sim_dataset), "default", "nope", V1)

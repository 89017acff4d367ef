"""Scoring against ground truth: the oracle scores zero, a baseline matches a straightforward loop."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from known_errors import prediction, shifted_joints, walk_truth

from realim.benchmark.prediction import Prediction
from realim.benchmark.protocol import Protocol, load_protocol
from realim.benchmark.score import HorizonMM, Truth, format_table, load_truth, score_prediction
from realim.format.dataset import open_dataset
from realim.models.baselines import constant_velocity, predict_baseline
from realim.schema import schema_errors
from realim.typing import NDArrayF64

V1 = load_protocol("realim-v1")
PAPER = load_protocol("paper")


@pytest.fixture(scope="module")
def truth(sim_dataset: Path) -> Truth:
    return load_truth(open_dataset(sim_dataset), "default", "test", V1)


def error_mm(horizons: HorizonMM | None, label: str) -> float:
    """The error at one horizon of a score record, in mm; the test fails where the record has none."""
    assert horizons is not None, "the record has no errors of this kind"
    value = horizons[label]
    assert value is not None, f"the record has no error at {label}"
    return value


def loop_scores(
    pred: NDArrayF64, gt: NDArrayF64, frames_by_label: dict[str, list[int]]
) -> tuple[dict[str, float], dict[str, float]]:
    """Path and pose errors per horizon, computed window by window with plain Python.

    Args:
        pred: (W, F, 18, 3) predicted joints, m.
        gt: (W, F, 18, 3) true joints, m.
        frames_by_label: horizon label -> the future frames it averages.

    Returns:
        Path and pose errors, horizon label -> mm.
    """
    path: dict[str, float] = {}
    pose: dict[str, float] = {}
    for label, frames in frames_by_label.items():
        p_sum = q_sum = 0.0
        for w in range(pred.shape[0]):
            p_w = q_w = 0.0
            for f in frames:
                p_w += float(np.hypot(*(pred[w, f, 17, :2] - gt[w, f, 17, :2])))
                q = 0.0
                for j in range(17):
                    q += float(np.linalg.norm((pred[w, f, j] - pred[w, f, 17]) - (gt[w, f, j] - gt[w, f, 17])))
                q_w += q / 17
            p_sum += p_w / len(frames)
            q_sum += q_w / len(frames)
        path[label] = 1000 * p_sum / pred.shape[0]
        pose[label] = 1000 * q_sum / pred.shape[0]
    return path, pose


def test_oracle_scores_zero_and_is_marked(sim_dataset: Path, truth: Truth) -> None:
    pred = predict_baseline("oracle", open_dataset(sim_dataset), "default", "test", V1)
    result = score_prediction(pred, truth, V1, bootstrap_rounds=50)
    assert result["oracle"] is True and result["windows"] == len(truth.index) > 50
    assert result["pose_mm"] is not None
    assert all(v == 0 for v in result["path_mm"].values()) and all(v == 0 for v in result["pose_mm"].values())
    assert result["collision_rate"]["ground_truth"] == 0.0


@pytest.mark.parametrize("protocol", [V1, PAPER], ids=["realim-v1", "paper"])
def test_constant_velocity_matches_a_plain_loop(sim_dataset: Path, protocol: Protocol) -> None:
    truth = load_truth(open_dataset(sim_dataset), "default", "test", protocol)
    joints = constant_velocity(truth.history, protocol.future)
    pred = Prediction(truth.index.window_ids(), joints, None, None, {"method": "cv", "split": "default"})
    result = score_prediction(pred, truth, protocol, bootstrap_rounds=50)
    frames = {h.label: list(h.frames) for h in (*protocol.horizons, *protocol.means)}
    sub = slice(0, 40)  # the loop is slow; 40 windows are plenty to catch an indexing error
    path, pose = loop_scores(joints[sub].astype(np.float64), truth.future[sub].astype(np.float64), frames)
    sub_result = score_prediction(replace(pred, window_ids=pred.window_ids[sub], joints=joints[sub]),
                                  replace(truth, history=truth.history[sub], future=truth.future[sub],
                                          interpolated=truth.interpolated[sub], seq_of_window=truth.seq_of_window[sub]),
                                  protocol, bootstrap_rounds=20)  # fmt: skip
    assert sub_result["pose_mm"] is not None
    for label in frames:
        assert sub_result["path_mm"][label] == pytest.approx(path[label], abs=1e-3)
        assert sub_result["pose_mm"][label] == pytest.approx(pose[label], abs=1e-3)
    assert 0 < error_mm(result["path_mm"], "0.5s") < error_mm(result["path_mm"], "3.0s")
    ci95_mm = result["ci95"]["path_mm"]["3.0s"]
    assert ci95_mm is not None
    lo, hi = ci95_mm
    assert lo < error_mm(result["path_mm"], "3.0s") < hi
    assert result["final_displacement_mm"] == pytest.approx(result["path_mm"]["3.0s"], rel=1e-6)


def test_paper_and_v1_differ_exactly_where_their_frames_do(sim_dataset: Path, truth: Truth) -> None:
    pred = predict_baseline("cv", open_dataset(sim_dataset), "default", "test", V1)
    v1 = score_prediction(pred, truth, V1, bootstrap_rounds=20)
    paper = score_prediction(replace(pred, metadata={**pred.metadata, "protocol": "paper"}), truth, PAPER,
                             bootstrap_rounds=20)  # fmt: skip
    for label in ("0.5s", "1.0s", "2.0s", "3.0s", "mean3s"):
        assert paper["path_mm"][label] == pytest.approx(v1["path_mm"][label])
    # frames 7, 8 lie further ahead than 6, 7
    assert error_mm(paper["path_mm"], "1.5s") > error_mm(v1["path_mm"], "1.5s")
    assert error_mm(paper["path_mm"], "mean2s") < error_mm(v1["path_mm"], "mean2s")  # omits the 2.0 s frame


def test_best_of_k_and_weighted(sim_dataset: Path, truth: Truth) -> None:
    cv = constant_velocity(truth.history, V1.future)
    samples = np.stack([cv, truth.future, cv], axis=1)  # the truth is one of three samples
    prob = np.tile(np.array([0.25, 0.5, 0.25], np.float32), (len(cv), 1))
    pred = Prediction(truth.index.window_ids(), cv, samples, prob, {"method": "k"})
    result = score_prediction(pred, truth, V1, bootstrap_rounds=20)
    mk = result["min_k"]
    assert mk is not None
    assert mk["k"] == 3 and all(v == 0 for v in mk["path_mm"].values())
    for label in result["path_mm"]:
        assert mk["weighted_path_mm"][label] == pytest.approx(0.5 * error_mm(result["path_mm"], label), abs=1e-3)


def test_breakdowns_add_up(truth: Truth, sim_dataset: Path) -> None:
    pred = predict_baseline("zero", open_dataset(sim_dataset), "default", "test", V1)
    result = score_prediction(pred, truth, V1, bootstrap_rounds=20)
    groups = result["per_sequence"].values()
    assert sum(g["windows"] for g in groups) == result["windows"]
    weighted = sum(g["windows"] * error_mm(g["path_mm"], "3.0s") for g in groups) / result["windows"]
    assert weighted == pytest.approx(result["path_mm"]["3.0s"], rel=1e-6)
    assert set(result["per_building"]) <= {"ha", "hb"}


def test_path_only_prediction_has_no_pose(truth: Truth) -> None:
    joints = constant_velocity(truth.history, V1.future)
    joints[:, :, :17] = np.nan
    pred = Prediction(truth.index.window_ids(), joints, None, None, {"method": "path"})
    result = score_prediction(pred, truth, V1, bootstrap_rounds=20)
    assert result["pose_mm"] is None and error_mm(result["path_mm"], "1.0s") > 0
    table = format_table(result)
    assert "pose (mm)" in table and "n/a" in table


def test_table_has_the_paper_layout(sim_dataset: Path, truth: Truth) -> None:
    pred = predict_baseline("cv", open_dataset(sim_dataset), "default", "test", V1)
    table = format_table(score_prediction(pred, truth, V1, bootstrap_rounds=20)).splitlines()
    assert table[1].split() == ["0.5s", "1.0s", "1.5s", "2.0s", "3.0s", "mean2s", "mean3s"]
    assert table[3].startswith("path (mm)") and table[5].startswith("pose (mm)")


def test_every_record_shape_conforms_to_the_score_schema(truth: Truth) -> None:
    """Full pose, path only and K samples: each record validates, and the schema is strict enough to catch drift."""
    cv = constant_velocity(truth.history, V1.future)
    path_only = cv.copy()
    path_only[:, :, :17] = np.nan
    samples = np.stack([cv, truth.future], axis=1)
    prob = np.full((len(cv), 2), 0.5, np.float32)
    ids = truth.index.window_ids()
    records = [
        score_prediction(Prediction(ids, cv, None, None, {"method": "cv"}), truth, V1, bootstrap_rounds=20),
        score_prediction(Prediction(ids, path_only, None, None, {"method": "p"}), truth, V1, bootstrap_rounds=20),
        score_prediction(Prediction(ids, cv, samples, prob, {"method": "k"}), truth, V1, bootstrap_rounds=20),
    ]
    for record in records:
        assert schema_errors(json.loads(json.dumps(record)), "score") == []
    broken = json.loads(json.dumps(records[0]))
    broken["path_mm"]["3.0s"] = -1.0
    building = next(iter(broken["per_building"]))
    broken["per_building"][building]["extra"] = 1
    del broken["scorer"]
    broken["intervals"]["method"] = "jackknife"
    broken["ci95_windows"]["path_mm"]["1.0s"] = [1.0]
    fields = {field for field, _ in schema_errors(broken, "score")}
    assert fields == {"(top level)", "path_mm.3.0s", f"per_building.{building}", "intervals.method",
                      "ci95_windows.path_mm.1.0s"}  # fmt: skip


def test_intervals_resample_blocks_within_the_few_test_sequences(truth: Truth, sim_dataset: Path) -> None:
    """On Sim-IM's overlapping windows the block interval is wider than the per-window one, at every horizon."""
    pred = predict_baseline("cv", open_dataset(sim_dataset), "default", "test", V1)
    result = score_prediction(pred, truth, V1, bootstrap_rounds=400)
    info = result["intervals"]
    assert info["method"] == "blocks" and info["blocks"] < 20  # 30 s sequences: too short for 4 window lengths
    assert info["block_frames"] == V1.window and info["block_windows"] == V1.window
    assert info["sequences"] == len(truth.index.sequence_ids) and "not of other recordings" in info["note"]
    for label in result["path_mm"]:
        block, window = result["ci95"]["path_mm"][label], result["ci95_windows"]["path_mm"][label]
        assert block is not None and window is not None
        assert block[0] < error_mm(result["path_mm"], label) < block[1]
        assert block[1] - block[0] > window[1] - window[0]
    assert "95% intervals by blocks" in format_table(result)


def test_an_exact_shift_scores_exactly_with_an_interval_of_zero_width() -> None:
    walk = walk_truth(V1, windows=200)
    joints = shifted_joints(walk, V1, 0.25, 0.0, seed=0)
    result = score_prediction(prediction(walk, joints, "shift", V1), walk, V1, bootstrap_rounds=100)
    for label in result["path_mm"]:
        assert result["path_mm"][label] == pytest.approx(250.0, abs=1e-3)
        assert result["ci95"]["path_mm"][label] == pytest.approx([250.0, 250.0], abs=1e-3)
    assert result["pose_mm"] is not None and all(v == pytest.approx(0.0, abs=1e-3) for v in result["pose_mm"].values())


def test_score_intervals_of_a_shift_plus_noise_cover_the_shift() -> None:
    """Shift 300 mm plus frame noise (sd 50 mm, AR(1) 0.8): the true mean error at every horizon is 300 mm.
    Over 25 seeds the block interval (ci95) covers it nearly always, the per-window one (ci95_windows) rarely."""
    walk = walk_truth(V1, windows=600)
    block_hits = window_hits = 0
    for seed in range(25):
        joints = shifted_joints(walk, V1, 0.3, 0.05, seed)
        result = score_prediction(prediction(walk, joints, "noisy", V1), walk, V1, bootstrap_rounds=300)
        block, window = result["ci95"]["path_mm"]["mean3s"], result["ci95_windows"]["path_mm"]["mean3s"]
        assert block is not None and window is not None
        block_hits += block[0] <= 300.0 <= block[1]
        window_hits += window[0] <= 300.0 <= window[1]
    assert block_hits >= 21 and window_hits <= 16, (block_hits, window_hits)

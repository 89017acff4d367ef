import numpy as np
import pytest

from realim.benchmark.prediction import Prediction
from realim.benchmark.protocol import load_protocol
from realim.format.skeleton import ROOT
from realim.models.evaluation import near_places, subset, turn_angle_deg, turning_windows
from realim.typing import NDArrayF64

V1 = load_protocol("realim-v1")


def walk(turn_deg: float, speed: float = 1.2, turn_at: int = 20) -> NDArrayF64:
    """A 30-frame 5 Hz walk along +x that turns by `turn_deg` at frame `turn_at`, (30, 18, 3) in map."""
    heading = np.where(np.arange(30) < turn_at, 0.0, np.radians(turn_deg))
    step = speed * 0.2 * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    root = np.cumsum(step, axis=0)
    joints = np.zeros((30, 18, 3))
    joints[:, :, :2] = root[:, None]
    joints[:, :, 2] = 0.9
    joints[:, 11, 1] += 0.1  # hips across the walking direction (the heading fallback)
    joints[:, 12, 1] -= 0.1
    return joints


def test_turns_are_found_from_the_path_alone() -> None:
    windows = np.stack([walk(0.0), walk(30.0), walk(90.0), walk(-120.0), walk(90.0, speed=0.1), walk(90.0, turn_at=29)])
    history, future = windows[:, :15], windows[:, 15:]
    angle = turn_angle_deg(history, future, V1)
    assert angle[:4] == pytest.approx([0.0, 30.0, 90.0, 120.0], abs=1e-6)
    turning = turning_windows(history, future, V1)
    # straight and gentle: no; 90 and 120 deg: yes; barely moving: no; turning in the very last step: too late
    assert turning.tolist() == [False, False, True, True, False, False]


def test_near_places_checks_every_future_root() -> None:
    future = walk(0.0)[None, 15:]  # x from 3.84 m to 7.2 m along y = 0
    assert near_places(future, np.array([[6.0, 1.5]]), 2.0).tolist() == [True]
    assert near_places(future, np.array([[6.0, 2.5], [-3.0, 0.0]]), 2.0).tolist() == [False]
    assert near_places(future, np.zeros((0, 2)), 2.0).tolist() == [False]


def test_subset_keeps_rows_of_prediction_and_truth_together() -> None:
    from realim.benchmark.score import Truth
    from realim.benchmark.windows import WindowIndex

    w = 4
    future = np.arange(w * 15 * 18 * 3, dtype=np.float32).reshape(w, 15, 18, 3)
    pred = Prediction(window_ids=np.array(["s.0", "s.1", "s.2", "s.3"]), joints=future + 1, samples=None,
                      prob=None, metadata={})  # fmt: skip
    index = WindowIndex(V1, ("s",), (), (np.arange(w),), np.array([0, w]))
    truth = Truth(index=index, history=future, future=future, interpolated=np.zeros(w, dtype=bool), grids=(),
                  buildings=("b",), seq_of_window=np.zeros(w, dtype=np.int64))  # fmt: skip
    p, t = subset(pred, truth, np.array([False, True, False, True]))
    assert p.window_ids.tolist() == ["s.1", "s.3"] and np.array_equal(p.joints - 1, t.future)
    assert t.seq_of_window.tolist() == [0, 0] and t.history.shape[0] == 2
    assert np.array_equal(t.future[:, :, ROOT], future[[1, 3], :, ROOT])

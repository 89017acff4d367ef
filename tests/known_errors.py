"""Scored sets and forecasts whose errors are known exactly, for testing intervals and comparisons.

A person walks straight along map x at 1.2 m/s; the protocol's stride-1 windows are cut from the walk, so
neighbouring windows share 29 of 30 frames, as on real data. A forecast is the true future moved along x by a
constant shift plus a noise that belongs to the *time frame*, not to the window (an AR(1) process over the
sequence's grid frames): two windows that forecast the same instant see the same noise, so their errors are
correlated exactly as overlapping windows' are. With noise far below the shift, the root error at every frame
is shift + noise, whose expectation is the shift: the true mean error at every horizon.
"""

import numpy as np

from realim.benchmark.prediction import Prediction
from realim.benchmark.protocol import Protocol
from realim.benchmark.score import Truth
from realim.benchmark.windows import WindowIndex
from realim.format.maps import FREE, OccupancyGrid
from realim.format.skeleton import NUM_JOINTS, ROOT
from realim.typing import NDArrayF32, NDArrayF64

SPEED_M_S = 1.2
AR_COEFF = 0.8  # noise correlation between consecutive frames (0.2 s apart): it fades over about 2 s


def walk_truth(protocol: Protocol, *, sequences: int = 2, windows: int = 600) -> Truth:
    """A scored set of `sequences` straight walks of `windows` stride-1 windows each, on free floor.

    Sequence s walks along y = 2 s m; limbs sit at fixed offsets from the root, so any forecast that moves
    every joint alike has pose error zero.
    """
    frames = windows + protocol.window - 1
    offsets = np.random.default_rng(0).normal(0.0, 0.3, (NUM_JOINTS, 3))
    offsets[ROOT] = 0.0
    ids = tuple(f"walk{s}" for s in range(sequences))
    starts = tuple(np.arange(windows, dtype=np.int64) for _ in ids)
    span = np.arange(protocol.window)
    history, future = [], []
    for s in range(sequences):
        t_s = np.arange(frames) / protocol.rate_hz
        root = np.stack([SPEED_M_S * t_s, np.full(frames, 2.0 * s), np.full(frames, 0.9)], axis=-1)
        track = (root[:, None, :] + offsets[None]).astype(np.float32)  # (frames, 18, 3)
        win = track[starts[s][:, None] + span]
        history.append(win[:, : protocol.history])
        future.append(win[:, protocol.history :])
    grid = OccupancyGrid(data=np.full((8, 400), FREE, dtype=np.int8), resolution_m=1.0, origin_xy_m=(-10.0, -4.0))
    return Truth(
        index=WindowIndex(protocol, ids, (), starts, np.arange(sequences + 1, dtype=np.int64) * windows),
        history=np.concatenate(history),
        future=np.concatenate(future),
        interpolated=np.zeros(sequences * windows, dtype=bool),
        grids=(grid,) * sequences,
        buildings=("b",) * sequences,
        seq_of_window=np.repeat(np.arange(sequences), windows),
    )


def frame_noise(rng: np.random.Generator, frames: int, sigma_m: float) -> NDArrayF64:
    """(frames,) stationary AR(1) noise with marginal standard deviation `sigma_m`, metres."""
    innovations = rng.normal(0.0, sigma_m * np.sqrt(1.0 - AR_COEFF**2), frames)
    out = np.empty(frames)
    out[0] = rng.normal(0.0, sigma_m)
    for t in range(1, frames):
        out[t] = AR_COEFF * out[t - 1] + innovations[t]
    return out


def shifted_joints(truth: Truth, protocol: Protocol, shift_m: float, sigma_m: float, seed: int) -> NDArrayF32:
    """(W, F, 18, 3) forecasts: the truth moved along x by `shift_m` plus AR(1) noise of the forecast instant."""
    rng = np.random.default_rng(seed)
    joints = truth.future.copy()
    per_seq = np.bincount(truth.seq_of_window)
    row = 0
    for n in per_seq:
        noise = frame_noise(rng, n + protocol.window - 1, sigma_m)
        at = np.arange(n)[:, None] + protocol.history + np.arange(protocol.future)  # frame of each forecast
        joints[row : row + n, :, :, 0] += (shift_m + noise[at])[:, :, None].astype(np.float32)
        row += n
    return joints


def prediction(truth: Truth, joints: NDArrayF32, method: str, protocol: Protocol) -> Prediction:
    """An in-memory prediction of the walk set."""
    meta = {"method": method, "split": "walk", "set": "test", "protocol": protocol.name,
            "protocol_sha256": protocol.sha256, "dataset": {"name": "walk", "version": "1"}}  # fmt: skip
    ids = np.array([f"{sid}.{s}" for sid, st in zip(truth.index.sequence_ids, truth.index.starts, strict=True)
                    for s in st])  # fmt: skip
    return Prediction(ids, joints, None, None, meta)

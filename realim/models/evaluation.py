"""Subsets of the scored windows for the reference models' results (numpy only): turns, and turns at junctions.

A window *turns* when the heading of its last future second differs from its actor heading (the protocol's
heading rule on the history) by more than `min_turn_deg`, while the person still walks (at least
`min_speed_m_s` over that second). This needs only the path, so it applies to real recordings; with Sim-IM's
junction places it narrows to turns *at junctions* (`near_places`).
"""

from dataclasses import replace

import numpy as np

from realim.benchmark.prediction import Prediction
from realim.benchmark.protocol import Protocol
from realim.benchmark.score import Truth
from realim.benchmark.windows import actor_yaw
from realim.format.skeleton import ROOT
from realim.typing import NDArrayBool, NDArrayF64, NDArrayFloat

__all__ = ["near_places", "subset", "turn_angle_deg", "turning_windows"]


def turn_angle_deg(history_map: NDArrayFloat, future_map: NDArrayFloat, protocol: Protocol) -> NDArrayF64:
    """Heading change from the history to the end of the future, degrees in [0, 180].

    Both headings follow the protocol's rule (the root displacement between its heading frames, counted from
    the end of the history, then of the future).

    Args:
        history_map: (W, H, 18, 3) history joints in `map`, metres.
        future_map: (W, F, 18, 3) true future joints in `map`, metres.
    """
    change = actor_yaw(future_map, protocol) - actor_yaw(history_map, protocol)
    return np.degrees(np.abs(np.angle(np.exp(1j * change))))


def turning_windows(
    history_map: NDArrayFloat,
    future_map: NDArrayFloat,
    protocol: Protocol,
    *,
    min_turn_deg: float = 45.0,
    min_speed_m_s: float = 0.5,
) -> NDArrayBool:
    """(W,) True where the future turns by more than `min_turn_deg` and the person walks on at its end.

    Args:
        history_map: (W, H, 18, 3) history joints in `map`, metres.
        future_map: (W, F, 18, 3) true future joints in `map`, metres.
        protocol: gives the heading frames.
        min_turn_deg: smallest heading change that counts as a turn, degrees.
        min_speed_m_s: smallest mean root speed over the future's heading frames, m/s (a person standing
            still has no walking direction).
    """
    spec = protocol.heading
    root = future_map[:, :, ROOT, :2].astype(np.float64)
    travel = np.linalg.norm(root[:, spec.to_frame] - root[:, spec.from_frame], axis=-1)
    speed = travel * protocol.rate_hz / (spec.to_frame - spec.from_frame)
    return (turn_angle_deg(history_map, future_map, protocol) > min_turn_deg) & (speed >= min_speed_m_s)


def near_places(future_map: NDArrayFloat, places_xy_m: NDArrayFloat, radius_m: float) -> NDArrayBool:
    """(W,) True where some future root passes within `radius_m` of one of the places.

    Args:
        future_map: (W, F, 18, 3) true future joints in `map`, metres.
        places_xy_m: (P, 2) place positions in `map`, metres.
        radius_m: distance, metres.
    """
    if len(places_xy_m) == 0:
        return np.zeros(future_map.shape[0], dtype=bool)
    root = future_map[:, :, ROOT, :2].astype(np.float64)
    d = np.linalg.norm(root[:, :, None, :] - np.asarray(places_xy_m, dtype=np.float64)[None, None], axis=-1)
    return (d <= radius_m).any(axis=(1, 2))


def subset(pred: Prediction, truth: Truth, mask: NDArrayBool) -> tuple[Prediction, Truth]:
    """The windows of a prediction and its truth where `mask` is True, for `realim.benchmark.score.score_prediction`.

    Args:
        pred: a validated prediction, rows in the truth's window order.
        truth: the scored set.
        mask: (W,) windows to keep.
    """
    keep = np.flatnonzero(mask)
    sub_pred = replace(
        pred,
        window_ids=pred.window_ids[keep],
        joints=pred.joints[keep],
        samples=None if pred.samples is None else pred.samples[keep],
        prob=None if pred.prob is None else pred.prob[keep],
    )
    sub_truth = replace(
        truth,
        history=truth.history[keep],
        future=truth.future[keep],
        interpolated=truth.interpolated[keep],
        seq_of_window=truth.seq_of_window[keep],
    )
    return sub_pred, sub_truth

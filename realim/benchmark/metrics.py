"""Forecast errors: path, pose, final displacement, collisions, best-of-K, bootstrap intervals.

All functions take metres and return metres (or fractions); reports convert to millimetres.
"""

import numpy as np

from realim.benchmark.protocol import Horizon
from realim.format.maps import OccupancyGrid
from realim.format.skeleton import ROOT
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat

__all__ = ["best_of_k", "bootstrap_ci", "collides", "densify_path", "horizon_errors", "path_errors", "pose_errors"]


def path_errors(pred: NDArrayFloat, gt: NDArrayFloat, dims: int = 2) -> NDArrayF64:
    """Root position error per window and frame.

    Args:
        pred: (..., F, 18, 3) predicted joints, metres.
        gt: (..., F, 18, 3) true joints, metres.
        dims: 2 for the floor plane (x, y), 3 for 3D.

    Returns:
        (..., F) L2 error of the root, metres.
    """
    d = pred[..., ROOT, :dims].astype(np.float64) - gt[..., ROOT, :dims]
    return np.sqrt((d * d).sum(-1))


def pose_errors(pred: NDArrayFloat, gt: NDArrayFloat) -> NDArrayF64:
    """Root-relative MPJPE over the 17 non-root joints per window and frame.

    Joints missing (NaN) in the ground truth are left out of the mean; a frame with none left is NaN. Computed
    in the inputs' precision (float32 keeps micrometres at building scale) and averaged in float64.

    Args:
        pred: (..., F, 18, 3) predicted joints, metres.
        gt: (..., F, 18, 3) true joints, metres.

    Returns:
        (..., F) mean joint error after subtracting each skeleton's own root, metres.
    """
    d = np.subtract(pred, gt)
    d -= d[..., ROOT : ROOT + 1, :].copy()  # (p_j - p_root) - (g_j - g_root), all joints at once, in place
    np.multiply(d, d, out=d)
    err = np.sqrt(d.sum(-1))  # the root's own term is exactly zero
    fast = err.sum(-1, dtype=np.float64) / (err.shape[-1] - 1)
    if np.isfinite(fast).all():
        return fast
    known = np.isfinite(err)  # some joints missing: average over the known non-root ones
    known[..., ROOT] = False
    count = known.sum(-1)
    total = np.where(known, err, 0.0).sum(-1, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def horizon_errors(per_frame: NDArrayFloat, horizons: tuple[Horizon, ...]) -> NDArrayF64:
    """Per-window error at each horizon: the mean over the horizon's frames.

    Args:
        per_frame: (W, F) errors.
        horizons: horizons (and means) to report.

    Returns:
        (W, H) errors, NaN where every frame of the horizon is NaN.
    """
    out = np.empty((per_frame.shape[0], len(horizons)))
    for k, h in enumerate(horizons):
        sel = per_frame[:, list(h.frames)]
        known = np.isfinite(sel)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[:, k] = np.where(known.any(-1), np.where(known, sel, 0.0).sum(-1) / known.sum(-1), np.nan)
    return out


def densify_path(start_xy: NDArrayFloat, path_xy: NDArrayFloat, step_m: float) -> NDArrayF32:
    """Points along each polyline from `start` through the path, at most `step_m` apart.

    Args:
        start_xy: (W, 2) last observed root, metres.
        path_xy: (W, F, 2) predicted roots, metres.
        step_m: sampling step, metres.

    Returns:
        (W, F * S + 1, 2) points, S samples per segment, chosen from the longest segment of all windows.
    """
    poly = np.concatenate([start_xy[:, None], path_xy], axis=1).astype(np.float32)  # float32: mm at 100 km
    seg = np.diff(poly, axis=1)
    longest = float(np.nanmax(np.linalg.norm(seg, axis=-1), initial=0.0))
    s = max(1, int(np.ceil(longest / step_m)))
    frac = (np.arange(s) / s).astype(np.float32)
    pts = poly[:, :-1, None, :] + frac[None, None, :, None] * seg[:, :, None, :]
    return np.concatenate([pts.reshape(poly.shape[0], -1, 2), poly[:, -1:]], axis=1)


def collides(grid: OccupancyGrid, start_xy: NDArrayFloat, path_xy: NDArrayFloat) -> NDArrayBool:
    """Whether each predicted root path enters an occupied cell of the map.

    The path runs from the last observed root through every predicted root, sampled at half a cell.

    Args:
        grid: the sequence's global occupancy map.
        start_xy: (W, 2) last observed root, metres.
        path_xy: (W, F, 2) predicted roots, metres.

    Returns:
        (W,) True where any sample lies on an occupied cell.
    """
    if start_xy.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    pts = densify_path(start_xy, path_xy, 0.5 * grid.resolution_m)
    return np.asarray(grid.occupied_at(pts).any(-1))


def best_of_k(per_frame_k: NDArrayFloat) -> NDArrayF64:
    """Index of the best sample per window: the one with the lowest mean error over all frames.

    Args:
        per_frame_k: (W, K, F) errors of K samples.

    Returns:
        (W,) int sample indices.
    """
    return np.argmin(np.nanmean(per_frame_k, axis=-1), axis=-1)


def bootstrap_ci(per_window: NDArrayFloat, *, rounds: int = 1000, level: float = 0.95, seed: int = 0) -> NDArrayF64:
    """Percentile bootstrap interval of the mean over windows, per column.

    Each round resamples the W windows with replacement (the same resamples for every column, so columns can
    be passed together); NaN entries are left out of their column's means.

    Args:
        per_window: (W, H) errors.
        rounds: bootstrap resamples.
        level: interval coverage.
        seed: resampling seed, so intervals are reproducible.

    Returns:
        (H, 2) lower and upper bounds.
    """
    w = per_window.shape[0]
    if w == 0:
        return np.full((per_window.shape[1], 2), np.nan)
    rng = np.random.default_rng(seed)
    counts = np.empty((rounds, w), dtype=np.float32)  # how often each window is drawn in each round
    for r in range(rounds):  # row by row: 3-5x faster than one (rounds x W) draw, which is memory-bound
        counts[r] = np.bincount(rng.integers(0, w, w, dtype=np.int32), minlength=w)
    known = np.isfinite(per_window)
    values = np.where(known, per_window, 0.0).astype(np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = (counts @ values).astype(np.float64) / (counts @ known.astype(np.float32))
    alpha = (1.0 - level) / 2.0
    return np.stack([np.nanquantile(means, alpha, axis=0), np.nanquantile(means, 1.0 - alpha, axis=0)], axis=-1)

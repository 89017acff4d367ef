"""Forecast errors: path, pose, final displacement, collisions, best-of-K, bootstrap intervals.

All functions take metres and return metres (or fractions); reports convert to millimetres.

Intervals resample *blocks* of windows, never single stride-1 windows alone: neighbouring windows share 29 of
their 30 frames, so their errors are nearly the same number, and a bootstrap that draws them independently
measures the noise of a set many times larger than the one scored. docs/protocol.md (Intervals) gives the
choices and their reasons.
"""

import math
from dataclasses import dataclass
from enum import StrEnum, unique
from typing import Final

import numpy as np
from scipy import special

from realim.benchmark.protocol import Horizon
from realim.format.maps import OccupancyGrid
from realim.format.skeleton import ROOT
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat, NDArrayInt

__all__ = [
    "BLOCK_WINDOW_LENGTHS",
    "MIN_BLOCKS",
    "MIN_CLUSTER_SEQUENCES",
    "IntervalMethod",
    "Resampling",
    "best_of_k",
    "bootstrap_ci",
    "bootstrap_means",
    "bootstrap_p_value",
    "collides",
    "densify_path",
    "holm",
    "horizon_errors",
    "path_errors",
    "percentile_interval",
    "pose_errors",
    "resampling",
]

# A test set of at least this many sequences is resampled by whole sequences: with fewer, a cluster bootstrap
# has too few distinct resamples (2 sequences: 3) and its intervals fall well short of their coverage.
MIN_CLUSTER_SEQUENCES: Final = 20
# Blocks within a sequence span this many window lengths of grid frames (4 x 30 frames = 24 s under realim-v1).
# Errors of windows one window length apart are nearly uncorrelated on Sim-IM, but the circular-block variance
# falls short by about (mean correlation lag) / (block length): 2 window lengths covered 92.6 %, 4 covered
# 94.2 % of a synthetic truth whose correlation reaches 25 windows (docs/protocol.md, Intervals).
BLOCK_WINDOW_LENGTHS: Final = 4
# Fewer blocks than this per round and blocks shrink, a window length at a time, down to one window length: a
# short test set cut into a handful of long blocks has no spread left to measure.
MIN_BLOCKS: Final = 20
_MAX_CHUNK: Final = 2_000_000  # rounds x candidates per chunk of the count matrix (8 MB in float32)
_FEW_DRAWS: Final = 256  # up to this many blocks per round are added up one by one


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


@unique
class IntervalMethod(StrEnum):
    """What a bootstrap round resamples, with replacement."""

    SEQUENCES = "sequences"  # whole sequences (clusters); the test set's sequences stand for unseen ones
    BLOCKS = "blocks"  # circular runs of consecutive windows within each sequence; conditional on the sequences
    WINDOWS = "windows"  # single windows, as if independent: optimistic on overlapping windows


@dataclass(frozen=True)
class Resampling:
    """Which units a bootstrap draws: the scored windows grouped into strata of candidate blocks.

    Attributes:
        method: what is resampled.
        seq_of_window: (W,) sequence index of each window; windows of a sequence in time order.
        block_windows: windows per block in each sequence (all 1 for `windows`; each sequence's count for
            `sequences`).
        block_frames: grid frames a block spans (`blocks`), else None.
    """

    method: IntervalMethod
    seq_of_window: NDArrayInt
    block_windows: tuple[int, ...]
    block_frames: int | None

    @property
    def sequences(self) -> int:
        """Sequence indices covered (0..S-1; a subset of windows may leave some of them empty)."""
        return len(self.block_windows)

    @property
    def window_counts(self) -> NDArrayInt:
        """(S,) windows of each sequence."""
        return np.bincount(self.seq_of_window, minlength=self.sequences)

    @property
    def units(self) -> int:
        """Random blocks drawn per round: W single windows, the non-empty sequences, or sum_s ceil(n_s / L_s) over
        the sequences longer than one block (a sequence that is one block adds the same windows every round)."""
        sizes = self.window_counts.tolist()
        if self.method is IntervalMethod.WINDOWS:
            return int(self.seq_of_window.size)
        if self.method is IntervalMethod.SEQUENCES:
            return sum(1 for n in sizes if n)
        return sum(math.ceil(n / b) for n, b in zip(sizes, self.block_windows, strict=True) if n > b)


def resampling(
    seq_of_window: NDArrayInt,
    start_frame: NDArrayInt,
    *,
    window_frames: int,
    method: IntervalMethod | None = None,
) -> Resampling:
    """The resampling design of a scored set.

    Args:
        seq_of_window: (W,) sequence index of each window, 0..S-1; a sequence's windows in time order.
        start_frame: (W,) grid frame each window starts at.
        window_frames: frames in one window (history + future: 30 under realim-v1).
        method: None picks `sequences` for at least MIN_CLUSTER_SEQUENCES sequences, else `blocks`.

    Returns:
        The design. Blocks span BLOCK_WINDOW_LENGTHS window lengths of frames, or fewer (down to one) where
        that leaves fewer than MIN_BLOCKS blocks: in windows, the span divided by the median step between the
        sequence's window starts (120 windows at stride 1; 1 where windows are further apart than a block, as
        on hidden-phase sets), at most the sequence's window count.
    """
    seq = np.asarray(seq_of_window, dtype=np.int64)
    start = np.asarray(start_frame, dtype=np.int64)
    n_seq = int(seq.max()) + 1 if seq.size else 0
    sizes = np.bincount(seq, minlength=n_seq).tolist()
    if method is None:
        many = sum(1 for n in sizes if n) >= MIN_CLUSTER_SEQUENCES
        method = IntervalMethod.SEQUENCES if many else IntervalMethod.BLOCKS
    if method is IntervalMethod.WINDOWS:
        return Resampling(method, seq, (1,) * n_seq, None)
    if method is IntervalMethod.SEQUENCES:
        return Resampling(method, seq, tuple(max(1, n) for n in sizes), None)
    steps = []
    for s in range(len(sizes)):
        gaps = np.diff(start[seq == s])
        steps.append(max(1.0, float(np.median(gaps))) if gaps.size else math.inf)
    for spans in range(BLOCK_WINDOW_LENGTHS, 0, -1):  # shorter blocks only where too few would fit
        block_frames = spans * window_frames
        lengths = tuple(
            int(min(max(n, 1), max(1, round(block_frames / step)))) for n, step in zip(sizes, steps, strict=True)
        )
        design = Resampling(method, seq, lengths, block_frames)
        if design.units >= MIN_BLOCKS:
            break
    return design


def _candidates(per_window: NDArrayFloat, design: Resampling) -> tuple[NDArrayF64, NDArrayInt, NDArrayInt]:
    """The blocks a round may draw, and how many each stratum draws.

    Returns:
        (N, 2H) sums of the known values, then counts of them, per candidate block (grouped by stratum);
        (G + 1,) cumulative candidate counts of the G strata; (G,) draws per round of each stratum.
    """
    known = np.isfinite(per_window)
    both = np.concatenate([np.where(known, per_window, 0.0), known], axis=1).astype(np.float64)
    if design.method is IntervalMethod.WINDOWS:  # one stratum: every window, drawn W times
        return both, np.array([0, both.shape[0]]), np.array([both.shape[0]])
    both = both[np.argsort(design.seq_of_window, kind="stable")]
    sizes = np.bincount(design.seq_of_window, minlength=design.sequences)
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    if design.method is IntervalMethod.SEQUENCES:  # one stratum: the totals of the non-empty sequences
        cum = np.concatenate([np.zeros((1, both.shape[1])), np.cumsum(both, axis=0)], axis=0)
        sums = (cum[bounds[1:]] - cum[bounds[:-1]])[sizes > 0]
        return sums, np.array([0, sums.shape[0]]), np.array([sums.shape[0]])
    parts, draws = [], []
    for s, length in enumerate(design.block_windows):  # a stratum per sequence: its n circular block sums
        part = both[bounds[s] : bounds[s + 1]]
        n = part.shape[0]
        ext = np.concatenate([part, part[: length - 1]], axis=0)  # blocks near the end wrap to the start
        cum = np.concatenate([np.zeros((1, part.shape[1])), np.cumsum(ext, axis=0)], axis=0)
        parts.append(cum[length : length + n] - cum[:n])
        draws.append(math.ceil(n / length))
    return np.concatenate(parts, axis=0), bounds, np.array(draws, dtype=np.int64)


def bootstrap_means(per_window: NDArrayFloat, design: Resampling, *, rounds: int, seed: int = 0) -> NDArrayF64:
    """Means over windows of `rounds` bootstrap resamples, per column.

    Each round draws, in every stratum, as many blocks as cover its windows, uniformly with replacement; the
    round's mean is the sum of the drawn blocks' known values over their count (NaN entries are left out of
    their column). Every column sees the same resamples, so columns (horizons, path and pose, or the
    differences of two methods) can be passed together and their means stay paired.

    Args:
        per_window: (W, H) values, windows in the design's order.
        design: the resampling design of the W windows.
        rounds: bootstrap resamples.
        seed: resampling seed, so intervals are reproducible.

    Returns:
        (rounds, H) resampled means; NaN where a round drew no known value of a column.
    """
    h = per_window.shape[1]
    if per_window.shape[0] == 0:
        return np.full((rounds, h), np.nan)
    sums, bounds, draws = _candidates(per_window, design)
    n = sums.shape[0]
    stratum = np.repeat(np.arange(draws.size), draws)
    lo, hi = bounds[:-1][stratum], bounds[1:][stratum]  # (B,) the candidate range of each drawn slot
    rng = np.random.default_rng(seed)
    totals = np.empty((rounds, 2 * h))
    if 4 * stratum.size <= n or stratum.size <= _FEW_DRAWS:  # blocks, sequences: add up the drawn blocks
        idx = rng.integers(lo, hi, size=(rounds, stratum.size))
        totals[:] = 0.0
        for j in range(stratum.size):  # one slot at a time: no (rounds, B, 2H) temporary to fill and reduce
            totals += sums[idx[:, j]]
    else:  # about one draw per candidate (single windows): a count matrix times the sums, through BLAS
        sums32 = sums.astype(np.float32)  # float32 sums: 1e-7 relative, far below the intervals' resolution
        bound_lo, bound_hi = (int(lo[0]), int(hi[0])) if draws.size == 1 else (lo, hi)  # scalars draw faster
        chunk = max(1, _MAX_CHUNK // n)
        counts = np.empty((min(chunk, rounds), n), dtype=np.float32)
        for r0 in range(0, rounds, chunk):
            rc = min(chunk, rounds - r0)
            for r in range(rc):  # row by row: 3-5x faster than one (rounds x W) draw, which is memory-bound
                counts[r] = np.bincount(rng.integers(bound_lo, bound_hi, stratum.size), minlength=n)
            totals[r0 : r0 + rc] = counts[:rc] @ sums32
    with np.errstate(invalid="ignore", divide="ignore"):
        return totals[:, :h] / totals[:, h:]


def _tail(alpha: float, units: int | None) -> float:
    """The share cut from each tail by the expanded percentile interval (Hesterberg 2015, The American
    Statistician 69(4)): the bootstrap spread of a mean of few units is too narrow by sqrt((B - 1) / B) and its
    normal tails too thin, so the tails are moved out to where the normal quantile equals
    sqrt(B / (B - 1)) t_{B-1} (B independent units: blocks, sequences or windows drawn per round). Large B
    gives alpha / 2."""
    if units is None or units < 2:
        return alpha / 2.0
    return float(special.ndtr(-math.sqrt(units / (units - 1)) * special.stdtrit(units - 1, 1.0 - alpha / 2.0)))


def percentile_interval(means: NDArrayFloat, level: float = 0.95, *, units: int | None = None) -> NDArrayF64:
    """Equal-tailed percentile interval of bootstrap means, expanded for few resampled units.

    Args:
        means: (R, H) resampled means.
        level: coverage.
        units: independent units drawn per round (`Resampling.units`); None for the plain percentile interval.

    Returns:
        (H, 2) lower and upper bounds; NaN for a column without a resampled mean, and everywhere for fewer
        than 2 units.
    """
    if units is not None and units < 2:  # one block: its resamples never vary, and that is not certainty
        return np.full((means.shape[1], 2), np.nan)
    tail = _tail(1.0 - level, units)
    quantile = np.nanquantile if np.isnan(means).any() else np.quantile
    with np.errstate(invalid="ignore"):
        bounds = quantile(means, [tail, 1.0 - tail], axis=0)
    return np.asarray(bounds, dtype=np.float64).T


def bootstrap_p_value(estimate: NDArrayFloat, means: NDArrayFloat, *, units: int | None = None) -> NDArrayF64:
    """Two-sided p-value of "the mean is zero" from a mean difference and its bootstrap spread, per column.

    t = estimate / sd of the bootstrap means, referred to Student's t with B - 1 degrees of freedom after the
    same sqrt(B / (B - 1)) expansion `percentile_interval` makes, so p < 1 - level where that interval leaves
    out zero (exactly for a normal bootstrap distribution; near the boundary a skewed one may disagree). Not a
    tail count of the resamples: those cannot go below 1 / R, and Holm's adjustment over many horizons would
    turn that floor into a false "no difference".

    Args:
        estimate: (H,) observed mean differences.
        means: (R, H) resampled mean differences.
        units: independent units drawn per round (`Resampling.units`); None for a normal reference.

    Returns:
        (H,) p-values in [0, 1]: 1 where the difference and its spread are both zero (identical forecasts), 0
        where a non-zero difference does not vary at all; NaN for a column without a resampled mean.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = np.nanstd(means, axis=0) if np.isnan(means).any() else np.std(means, axis=0)
        spread = np.where(spread <= 1e-12 * np.maximum(np.abs(estimate), 1e-300), 0.0, spread)  # rounding only
        t = np.where(estimate == 0, 0.0, np.abs(estimate) / spread)
        if units is None or units < 2:
            p = 2.0 * special.ndtr(-t)
        else:
            p = 2.0 * special.stdtr(units - 1, -t * math.sqrt((units - 1) / units))
    few = units is not None and units < 2
    return np.where(np.isfinite(estimate) & np.isfinite(spread) & (not few), p, np.nan)


def holm(p_values: NDArrayFloat) -> NDArrayF64:
    """Holm's step-down adjustment of p-values for testing all of them at once (NaN entries skipped).

    Args:
        p_values: (M,) raw p-values.

    Returns:
        (M,) adjusted p-values: reject those below the level and the family-wise error stays within it.
    """
    p = np.asarray(p_values, dtype=np.float64)
    out = np.full(p.shape, np.nan)
    known = np.flatnonzero(np.isfinite(p))
    order = known[np.argsort(p[known], kind="stable")]
    m = order.size
    out[order] = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    return out


def bootstrap_ci(per_window: NDArrayFloat, *, rounds: int = 1000, level: float = 0.95, seed: int = 0) -> NDArrayF64:
    """Percentile bootstrap interval of the mean over single windows drawn as if independent, per column.

    The per-window interval (`IntervalMethod.WINDOWS`): right for independent rows, optimistic for overlapping
    windows; scoring reports it beside the block interval, under its own name.

    Args:
        per_window: (W, H) errors.
        rounds: bootstrap resamples.
        level: interval coverage.
        seed: resampling seed, so intervals are reproducible.

    Returns:
        (H, 2) lower and upper bounds.
    """
    w = per_window.shape[0]
    design = Resampling(IntervalMethod.WINDOWS, np.zeros(w, dtype=np.int64), (1,) if w else (), None)
    return percentile_interval(bootstrap_means(per_window, design, rounds=rounds, seed=seed), level, units=w)

import numpy as np
import pytest

from realim.benchmark.metrics import (
    IntervalMethod,
    Resampling,
    bootstrap_ci,
    bootstrap_means,
    bootstrap_p_value,
    collides,
    holm,
    horizon_errors,
    path_errors,
    percentile_interval,
    pose_errors,
    resampling,
)
from realim.benchmark.protocol import Horizon
from realim.format.maps import FREE, OCCUPIED, OccupancyGrid
from realim.typing import NDArrayF64, NDArrayFloat


def skeletons(rng: np.random.Generator, w: int, f: int) -> NDArrayF64:
    return rng.normal(size=(w, f, 18, 3))


def loop_pose_error(pred: NDArrayFloat, gt: NDArrayFloat) -> NDArrayF64:
    out = np.zeros(pred.shape[:2])
    for i in range(pred.shape[0]):
        for t in range(pred.shape[1]):
            errs = [np.linalg.norm((pred[i, t, j] - pred[i, t, 17]) - (gt[i, t, j] - gt[i, t, 17])) for j in range(17)]
            out[i, t] = sum(errs) / 17
    return out


def test_hand_computed_path_and_pose() -> None:
    gt = np.zeros((1, 2, 18, 3))
    pred = np.zeros((1, 2, 18, 3))
    pred[0, 0, :, 0] = 0.3  # whole skeleton shifted 0.3 m in x: path error 0.3, pose error 0
    pred[0, 1, :, 1] = 0.4
    pred[0, 1, :, 2] = 5.0  # height ignored by the 2D path error
    pred[0, 1, 0, 0] = 0.17  # nose moved 0.17 m relative to the root: pose error 0.17 / 17
    assert np.allclose(path_errors(pred, gt), [[0.3, 0.4]])
    assert np.allclose(path_errors(pred, gt, dims=3), [[0.3, np.hypot(0.4, 5.0)]])
    assert np.allclose(pose_errors(pred, gt), [[0.0, 0.01]])


def test_pose_error_matches_a_plain_loop() -> None:
    rng = np.random.default_rng(1)
    pred, gt = skeletons(rng, 6, 4), skeletons(rng, 6, 4)
    assert np.allclose(pose_errors(pred, gt), loop_pose_error(pred, gt))


def test_pose_error_skips_missing_joints_and_is_nan_without_limbs() -> None:
    rng = np.random.default_rng(2)
    pred, gt = skeletons(rng, 2, 3), skeletons(rng, 2, 3)
    gt[0, :, 5] = np.nan
    full = pose_errors(pred, gt)
    p = pred[0] - pred[0, :, 17:18]
    g = gt[0] - gt[0, :, 17:18]
    keep = [j for j in range(17) if j != 5]
    assert np.allclose(full[0], np.linalg.norm(p[:, keep] - g[:, keep], axis=-1).mean(-1))
    gt[1, :, :17] = np.nan
    assert np.isnan(pose_errors(pred, gt)[1]).all()


def test_horizon_means_follow_the_frames() -> None:
    err = np.arange(30, dtype=float).reshape(2, 15)
    h = horizon_errors(err, (Horizon("0.5s", (1, 2)), Horizon("3.0s", (14,)), Horizon("mean2s", tuple(range(10)))))
    assert np.allclose(h, [[1.5, 14.0, 4.5], [16.5, 29.0, 19.5]])


def test_collision_of_a_path_through_a_wall() -> None:
    data = np.full((20, 40), FREE, dtype=np.int8)
    data[:, 20] = OCCUPIED  # a wall at x in [2.0, 2.1)
    grid = OccupancyGrid(data=data, resolution_m=0.1, origin_xy_m=(0.0, 0.0))
    start = np.array([[1.0, 1.0], [1.0, 1.0]])
    through = np.stack([np.linspace(1.3, 3.0, 5), np.full(5, 1.0)], -1)  # jumps over the wall between frames
    along = np.stack([np.linspace(1.1, 1.9, 5), np.full(5, 1.0)], -1)
    assert collides(grid, start, np.stack([through, along])).tolist() == [True, False]


def test_bootstrap_interval_brackets_the_mean_and_shrinks_with_data() -> None:
    rng = np.random.default_rng(3)
    small, large = rng.normal(1.0, 1.0, (100, 1)), rng.normal(1.0, 1.0, (10000, 1))
    ci_small, ci_large = bootstrap_ci(small, rounds=500), bootstrap_ci(large, rounds=500)
    assert ci_small[0, 0] < small.mean() < ci_small[0, 1]
    assert ci_large[0, 1] - ci_large[0, 0] < 0.2 * (ci_small[0, 1] - ci_small[0, 0])
    assert ci_large[0, 1] - ci_large[0, 0] == pytest.approx(2 * 1.96 / 100, rel=0.2)
    assert np.array_equal(bootstrap_ci(small, rounds=200, seed=7), bootstrap_ci(small, rounds=200, seed=7))


def overlapping_errors(rng: np.random.Generator, sequences: int, windows: int, reach: int = 15) -> NDArrayF64:
    """(S * windows, 1) per-window errors of stride-1 windows: each the mean of `reach` frames of white noise, so
    neighbouring windows share reach - 1 frames, as windows share frames of their future."""
    out = []
    for _ in range(sequences):
        frames = np.concatenate([[0.0], np.cumsum(rng.normal(size=windows + reach - 1))])
        out.append((frames[reach:] - frames[:-reach]) / reach)
    return np.concatenate(out)[:, None]


def test_block_sums_wrap_around_each_sequence_and_match_a_plain_loop() -> None:
    """Each round's mean is a mean over whole circular blocks: recomputed from the drawn starts by hand."""
    seq = np.repeat([0, 1], [7, 5])
    design = Resampling(IntervalMethod.BLOCKS, seq, (3, 2), 6)
    assert design.units == 3 + 3  # ceil(7 / 3) + ceil(5 / 2)
    values = np.arange(12, dtype=np.float64)[:, None] ** 2
    means = bootstrap_means(values, design, rounds=4, seed=5)
    rng = np.random.default_rng(5)
    starts = rng.integers(np.array([0, 0, 0, 7, 7, 7]), np.array([7, 7, 7, 12, 12, 12]), size=(4, 6))
    for r in range(4):
        rows = []
        for j, u in enumerate(starts[r]):
            first, n, length = (0, 7, 3) if j < 3 else (7, 5, 2)
            rows += [first + (u - first + k) % n for k in range(length)]
        assert means[r, 0] == pytest.approx(values[rows, 0].mean())


def test_design_blocks_span_four_window_lengths_of_frames() -> None:
    seq = np.repeat([0, 1, 2], [1500, 1500, 50])
    dense = np.concatenate([np.arange(1500), np.arange(1500), np.arange(50)])
    design = resampling(seq, dense, window_frames=30)
    assert design.method is IntervalMethod.BLOCKS and design.block_frames == 120
    assert design.block_windows == (120, 120, 50) and design.units == 13 + 13  # one block never varies
    sparse = resampling(seq, dense * 200, window_frames=30)  # windows 200 frames apart overlap nothing
    assert sparse.block_windows == (1, 1, 1) and sparse.units == 3050
    short = resampling(np.repeat([0, 1], 121), np.tile(np.arange(121), 2), window_frames=30)
    assert short.block_frames == 30 and short.block_windows == (30, 30) and short.units == 10  # never below 30
    tiny = resampling(np.zeros(40, dtype=np.int64), np.arange(40), window_frames=30)
    assert tiny.block_windows == (30,) and tiny.units == 2
    assert np.isnan(percentile_interval(np.ones((10, 1)), units=1)).all()  # one block: no interval at all
    whole = resampling(np.repeat([0, 2], 4), np.tile(np.arange(4), 2), window_frames=30)  # sequence 1 is empty
    assert whole.block_windows == (4, 1, 4) and whole.units == 0  # each sequence one block: nothing varies
    many = resampling(np.repeat(np.arange(25), 10), np.tile(np.arange(10), 25), window_frames=30)
    assert many.method is IntervalMethod.SEQUENCES and many.units == 25


def test_sequence_resampling_draws_whole_sequences() -> None:
    """With one window value per sequence kind, every resampled mean is a mix of whole sequences' sums."""
    seq = np.repeat(np.arange(3), [2, 3, 5])
    values = np.repeat([1.0, 10.0, 100.0], [2, 3, 5])[:, None]
    design = resampling(seq, np.zeros(10, dtype=np.int64), window_frames=30, method=IntervalMethod.SEQUENCES)
    means = bootstrap_means(values, design, rounds=300, seed=0)[:, 0]
    mixes = {(a, b, c) for a in range(4) for b in range(4) for c in range(4) if a + b + c == 3}
    allowed = {round((2 * a + 30 * b + 500 * c) / (2 * a + 3 * b + 5 * c), 9) for a, b, c in mixes}
    assert {round(float(m), 9) for m in means} <= allowed and len(set(means.round(9))) > 3


def test_block_intervals_are_wider_than_per_window_ones_on_overlapping_windows() -> None:
    errors = overlapping_errors(np.random.default_rng(1), 2, 1200)
    seq = np.repeat([0, 1], 1200)
    start = np.tile(np.arange(1200), 2)
    block = percentile_interval(
        bootstrap_means(errors, resampling(seq, start, window_frames=30), rounds=1000), units=20
    )
    window = bootstrap_ci(errors)
    assert block[0, 0] < errors.mean() < block[0, 1]
    assert np.diff(block[0]) > 2.5 * np.diff(window[0])  # sqrt(15) ~ 3.9 for the mean of 15 shared frames


def test_block_intervals_cover_the_truth_at_their_nominal_rate() -> None:
    """300 seeds of 2 sequences x 1200 overlapping windows with true mean 0: the block interval covers it about
    95 % of the time (binomial sd 1.3 %); the per-window one, on the first 40 seeds, far less often."""
    seq = np.repeat([0, 1], 1200)
    design = resampling(seq, np.tile(np.arange(1200), 2), window_frames=30)
    windows = Resampling(IntervalMethod.WINDOWS, np.zeros(2400, dtype=np.int64), (1,), None)
    block_hits = window_hits = 0
    for seed in range(300):
        errors = overlapping_errors(np.random.default_rng(seed), 2, 1200)
        lo, hi = percentile_interval(bootstrap_means(errors, design, rounds=400, seed=seed), units=design.units)[0]
        block_hits += lo <= 0.0 <= hi
        if seed < 40:
            lo, hi = percentile_interval(bootstrap_means(errors, windows, rounds=200, seed=seed), units=2400)[0]
            window_hits += lo <= 0.0 <= hi
    assert 0.915 <= block_hits / 300 <= 0.985, block_hits
    assert window_hits / 40 < 0.6, window_hits


def test_expanded_interval_widens_for_few_units_and_p_is_its_dual() -> None:
    rng = np.random.default_rng(2)
    means = rng.normal(0.3, 0.1, (20000, 1))
    plain, few = percentile_interval(means), percentile_interval(means, units=5)
    assert plain[0] == pytest.approx([0.3 - 0.196, 0.3 + 0.196], abs=0.005)
    # t_4 at 97.5 % is 2.776, times sqrt(5 / 4)
    assert few[0, 1] - 0.3 == pytest.approx(2.776 * np.sqrt(5 / 4) * 0.1, rel=0.02)
    for units in (None, 5, 40):
        lo, hi = percentile_interval(means, units=units)[0]
        p = bootstrap_p_value(np.array([0.3]), means, units=units)[0]
        shifted = bootstrap_p_value(np.array([0.3 - lo]), means - lo, units=units)[0]  # zero on the low bound
        assert (p < 0.05) == (lo > 0.0) and hi > 0.3
        assert shifted == pytest.approx(0.05, abs=0.005)
    assert bootstrap_p_value(np.zeros(1), np.zeros((10, 1)))[0] == 1.0
    assert bootstrap_p_value(np.full(1, 0.1), np.full((10, 1), 0.1))[0] == 0.0


def test_holm_matches_a_hand_computation() -> None:
    p = np.array([0.01, 0.04, 0.03, np.nan, 0.005])
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 -> 0.02, 0.03, 0.06, 0.04 -> running max 0.02, 0.03, 0.06, 0.06
    assert np.allclose(holm(p), [0.03, 0.06, 0.06, np.nan, 0.02], equal_nan=True)

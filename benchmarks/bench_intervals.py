"""Interval bootstraps: speed (budget: blocks of 10,000 windows within 0.2 s), coverage on a known truth, and the
widths of block and per-window intervals on a scored file.

Run:
    .venv/bin/python -m benchmarks.bench_intervals speed [--repeats 7]
    .venv/bin/python -m benchmarks.bench_intervals coverage [--seeds 300]
    .venv/bin/python -m benchmarks.bench_intervals widths PREDICTION --dataset D [--split S --set SET]

speed: 10,000 windows in 9 sequences (stride 1), 14 columns (7 horizons of path and pose), 1,000 rounds, one
core: the whole interval of `realim score` (design, resampling, percentiles), for blocks, whole sequences and
single windows, median of the repeats.

coverage: 2 sequences of 1,200 stride-1 windows whose error is the mean of 15 future frames of an AR(1) noise
(0.8 per 0.2 s step), true mean 0, so windows overlap as on real data; the share of seeds whose 95 % interval
covers 0, for blocks of 1, 2 and 4 window lengths and for single windows (binomial sd about 1.3 % at 300 seeds);
then, as `realim compare` tests two such forecasts with no true difference, the share of seeds whose p-value
falls below 0.05 (nominal 5 %).

widths: the half-widths of the 95 % intervals of a prediction file on a dataset, resampling blocks of 1, 2, 4
and 8 window lengths, whole sequences and single windows, and each block width over the per-window one; then,
per sequence, the correlation of per-window errors (path, 3.0 s and mean over 3 s) 1 to 120 windows apart.
"""

import argparse
from pathlib import Path

import numpy as np

from benchmarks.common import median_time, pin_one_core
from realim.benchmark.compare import window_errors
from realim.benchmark.metrics import (
    IntervalMethod,
    Resampling,
    bootstrap_means,
    bootstrap_p_value,
    percentile_interval,
    resampling,
)
from realim.benchmark.prediction import read_prediction
from realim.benchmark.protocol import load_protocol
from realim.benchmark.score import load_truth
from realim.format.dataset import open_dataset
from realim.typing import NDArrayF64, NDArrayInt

WINDOW_FRAMES = 30
AR_COEFF = 0.8


def interval(values: NDArrayF64, design: Resampling, rounds: int, seed: int = 0) -> NDArrayF64:
    """(H, 2) 95 % interval, as `realim score` computes it."""
    return percentile_interval(bootstrap_means(values, design, rounds=rounds, seed=seed), units=design.units)


def fixed_blocks(seq: NDArrayInt, windows: int) -> Resampling:
    """Blocks of exactly `windows` stride-1 windows in every sequence (no shrinking)."""
    return Resampling(IntervalMethod.BLOCKS, seq, (windows,) * (int(seq.max()) + 1), windows)


def speed(repeats: int) -> None:
    """Print the median time of each resampling of 10,000 windows."""
    core = pin_one_core()
    rng = np.random.default_rng(0)
    w, sequences = 10_000, 9
    seq = np.minimum(np.arange(w) * sequences // w, sequences - 1)
    start = np.arange(w) - np.searchsorted(seq, seq)  # 0, 1, ... within each sequence
    values = rng.gamma(2.0, 0.2, (w, 14))
    print(f"one core (cpu {core}), {w} windows in {sequences} sequences, 14 columns, 1000 rounds, median of {repeats}:")
    for method in IntervalMethod:

        def run(m: IntervalMethod = method) -> NDArrayF64:
            return interval(values, resampling(seq, start, window_frames=WINDOW_FRAMES, method=m), 1000)

        seconds, _ = median_time(run, repeats)
        budget = "   (budget 0.2 s)" if method is IntervalMethod.BLOCKS else ""
        print(f"  {method.value:<10} {seconds * 1000:7.1f} ms{budget}")


def overlapping(rng: np.random.Generator, sequences: int, windows: int) -> NDArrayF64:
    """(S * windows, 1) errors: each window's mean of its 15 future frames of one AR(1) noise per sequence."""
    out = []
    for _ in range(sequences):
        frames = windows + WINDOW_FRAMES - 1
        noise = np.empty(frames)
        noise[0] = rng.normal()
        steps = rng.normal(0.0, np.sqrt(1.0 - AR_COEFF**2), frames)
        for t in range(1, frames):
            noise[t] = AR_COEFF * noise[t - 1] + steps[t]
        cum = np.concatenate([[0.0], np.cumsum(noise)])
        out.append((cum[WINDOW_FRAMES : WINDOW_FRAMES + windows] - cum[15 : 15 + windows]) / 15)
    return np.concatenate(out)[:, None]


def coverage(seeds: int) -> None:
    """Print the share of seeds whose interval covers the true mean, per resampling."""
    windows = 1200
    seq = np.repeat([0, 1], windows)
    designs = {f"blocks of {k * WINDOW_FRAMES} frames": fixed_blocks(seq, k * WINDOW_FRAMES) for k in (1, 2, 4)}
    designs["single windows"] = Resampling(IntervalMethod.WINDOWS, np.zeros(2 * windows, dtype=np.int64), (1,), None)
    hits = dict.fromkeys(designs, 0)
    paired = resampling(seq, np.tile(np.arange(windows), 2), window_frames=WINDOW_FRAMES)
    false_calls = 0
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        errors = overlapping(rng, 2, windows)
        for name, design in designs.items():
            lo, hi = interval(errors, design, 1000, seed)[0]
            hits[name] += int(lo <= 0.0 <= hi)
        diff = errors - overlapping(rng, 2, windows)  # B: the same law, its own noise
        means = bootstrap_means(diff, paired, rounds=1000, seed=seed)
        false_calls += int(bootstrap_p_value(diff.mean(0), means, units=paired.units)[0] < 0.05)
    print(f"coverage of the true mean by 95 % intervals, 2 x {windows} windows, {seeds} seeds, 1000 rounds:")
    for name, design in designs.items():
        print(f"  {name:<22} {design.units:5d} units   {hits[name] / seeds:6.1%}")
    print(f"paired comparison without a true difference ({paired.block_frames}-frame blocks, {paired.units} per "
          f"round): p < 0.05 in {false_calls / seeds:.1%} of seeds (nominal 5 %)")  # fmt: skip


def widths(prediction: Path, dataset_path: Path, split: str, set_name: str) -> None:
    """Print the interval half-widths of one file on one set, by resampling."""
    protocol = load_protocol("realim-v1")
    truth = load_truth(open_dataset(dataset_path), split, set_name, protocol)
    pred = read_prediction(prediction, protocol=protocol, expected_ids=truth.index.window_ids(), split=split,
                           set_name=set_name)  # fmt: skip
    errors = window_errors(pred, truth, protocol)
    seq = truth.seq_of_window
    designs = {f"blocks {k * protocol.window} frames": fixed_blocks(seq, k * protocol.window) for k in (1, 2, 4, 8)}
    designs["whole sequences"] = resampling(seq, seq, window_frames=protocol.window, method=IntervalMethod.SEQUENCES)
    designs["single windows"] = resampling(seq, seq, window_frames=protocol.window, method=IntervalMethod.WINDOWS)
    labels = ("1.0s", "3.0s", "mean3s")
    cols = [protocol.labels.index(lab) for lab in labels]
    per_window = interval(errors.path_m[:, cols], designs["single windows"], 1000)
    base = (per_window[:, 1] - per_window[:, 0]) / 2
    print(f"{prediction.name}: {len(seq)} windows in {int(seq.max()) + 1} sequences of {split}/{set_name}; path "
          f"error 95 % half-widths, mm (x per-window)")  # fmt: skip
    print(f"  {'resampling':<22}{'units':>6}" + "".join(f"{lab:>18}" for lab in labels))
    for name, design in designs.items():
        bounds = interval(errors.path_m[:, cols], design, 1000)
        half = (bounds[:, 1] - bounds[:, 0]) / 2
        cells = "".join(f"{h * 1000:>10.1f} ({h / b:4.2f}x)" for h, b in zip(half, base, strict=True))
        print(f"  {name:<22}{design.units:>6}{cells}")
    lags = (1, 10, 30, 60, 120)
    print("correlation of per-window path errors, lags " + ", ".join(map(str, lags)) + " windows:")
    for s, seq_id in enumerate(truth.index.sequence_ids):
        for lab in ("3.0s", "mean3s"):
            x = errors.path_m[seq == s, protocol.labels.index(lab)]
            x = x - x.mean()
            rho = [float(np.dot(x[:-k], x[k:]) / np.dot(x, x)) for k in lags]
            print(f"  {seq_id} {lab:<7}" + " ".join(f"{r:6.2f}" for r in rho))


def main() -> None:
    """Parse the mode and run it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    sub.add_parser("speed").add_argument("--repeats", type=int, default=7)
    sub.add_parser("coverage").add_argument("--seeds", type=int, default=300)
    w = sub.add_parser("widths")
    w.add_argument("prediction", type=Path)
    w.add_argument("--dataset", type=Path, required=True)
    w.add_argument("--split", default="default")
    w.add_argument("--set", dest="set_name", default="test")
    args = parser.parse_args()
    if args.mode == "speed":
        speed(args.repeats)
    elif args.mode == "coverage":
        coverage(args.seeds)
    else:
        widths(args.prediction, args.dataset, args.split, args.set_name)


if __name__ == "__main__":
    main()

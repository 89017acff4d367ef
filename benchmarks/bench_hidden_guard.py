"""What a hidden phase's guard buys: a bracketing attack on the served inputs against constant velocity.

Run: .venv/bin/python -m benchmarks.bench_hidden_guard [--dataset FOLDER]

A participant holding the served histories of a hidden phase knows, for each scored window A, the history of
the next served window B of the same sequence and (from the window ids) how far after A it starts. The attack
fills A's future by a cubic Hermite curve from A's last history root (with its last velocity) to B's first
history root (with its first velocity); constant velocity uses A's history only. For each guard (the protocol's
`hidden.guard_s`), the table gives the windows kept and the mean path error of both over 3 s and at 3 s, on
every sequence of the default Sim-IM dataset (5 buildings x 2 sequences x 4 minutes, seed 0), simulated into a
temporary folder unless --dataset names one.
"""

import argparse
import itertools
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from realim.benchmark.hidden import hidden_mask
from realim.benchmark.protocol import HiddenSpec, Protocol, load_protocol
from realim.benchmark.windows import WindowIndex, build_index
from realim.format.dataset import open_dataset
from realim.format.skeleton import ROOT
from realim.sim.synth import SynthConfig, synth_canonical
from realim.typing import NDArrayF64

GUARDS_S = (0.0, 3.0, 5.0, 10.0, 15.0, 20.0, 30.0, 60.0)


def hermite(
    p0: NDArrayF64, v0: NDArrayF64, p1: NDArrayF64, v1: NDArrayF64, span_s: float, t_s: NDArrayF64
) -> NDArrayF64:
    """(T, 2) points of the cubic Hermite curve from (p0, v0) at 0 to (p1, v1) at span_s, at times t_s."""
    u = (t_s / span_s)[:, None]
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    out: NDArrayF64 = h00 * p0 + h10 * span_s * v0 + h01 * p1 + h11 * span_s * v1
    return out


def attack(index: WindowIndex, keep: np.ndarray, protocol: Protocol) -> tuple[int, float, float, float, float, float]:
    """Over kept windows with a successor: (pairs, bracket mean3s mm, bracket 3.0s mm, cv mean3s mm, cv 3.0s mm,
    best blend mean3s mm). The blend w * bracket + (1 - w) * cv takes the w in 0, 0.1, ..., 1 that does best on
    these very windows, an upper bound on what the two together give away."""
    dt = 1.0 / protocol.rate_hz
    future_t = dt * np.arange(1, protocol.future + 1, dtype=np.float64)
    errs_b, errs_cv = [], []
    for s, track in enumerate(index.tracks):
        rows = np.arange(index.offsets[s], index.offsets[s + 1])
        starts = index.starts[s][keep[rows]]
        root = track.joints_map[:, ROOT, :2].astype(np.float64)
        for a, b in itertools.pairwise(starts):
            last = a + protocol.history - 1
            p0, v0 = root[last], (root[last] - root[last - 2]) / (2 * dt)
            p1, v1 = root[b], (root[b + 2] - root[b]) / (2 * dt)
            truth = root[last + 1 : last + 1 + protocol.future]
            bracket = hermite(p0, v0, p1, v1, (b - last) * dt, future_t)
            cv = p0 + future_t[:, None] * v0
            errs_b.append(bracket - truth)
            errs_cv.append(cv - truth)
    db, dcv = np.array(errs_b) * 1000, np.array(errs_cv) * 1000  # (P, F, 2) mm
    eb, ecv = np.linalg.norm(db, axis=-1), np.linalg.norm(dcv, axis=-1)
    blend = min(float(np.linalg.norm(w * db + (1 - w) * dcv, axis=-1).mean()) for w in np.linspace(0, 1, 11))
    return len(eb), float(eb.mean()), float(eb[:, -1].mean()), float(ecv.mean()), float(ecv[:, -1].mean()), blend


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, help="a canonical dataset to use instead of simulating one")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.dataset or synth_canonical(Path(tmp) / "sim", SynthConfig(), progress=False)
        ds = open_dataset(folder)
        readers = list(ds.sequences())
        base = load_protocol("realim-v1")
        print(f"{len(readers)} sequences; stride-1 windows: {len(build_index(readers, base))}")
        print(f"{'guard_s':>8} {'windows':>8} {'pairs':>6} {'bracket mean3s':>15} {'bracket 3.0s':>13} "
              f"{'cv mean3s':>10} {'cv 3.0s':>8} {'blend mean3s':>13}")  # fmt: skip
        for guard_s in GUARDS_S:
            protocol = replace(base, hidden=HiddenSpec(guard_s=guard_s))
            index = build_index(readers, protocol)
            keep = hidden_mask(index, [r.meta.actor for r in readers])
            pairs, b_mean, b_end, cv_mean, cv_end, blend = attack(index, keep, protocol)
            print(f"{guard_s:>8.1f} {int(keep.sum()):>8} {pairs:>6} {b_mean:>15.1f} {b_end:>13.1f} {cv_mean:>10.1f} "
                  f"{cv_end:>8.1f} {blend:>13.1f}")  # fmt: skip


if __name__ == "__main__":
    main()

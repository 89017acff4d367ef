"""The follow-ahead task score (issue 14): time per 4-minute sequence on one core (budget: 60 s), and Table III
on the default simulated dataset with cv, Kalman and the reference PathNet+GRU as forecasts.

Run: .venv/bin/python -m benchmarks.bench_followahead [--dataset DIR] [--no-model]

Without --dataset it simulates the default dataset (`realim synth` defaults: 5 buildings x 2 sequences x 4 min,
seed 0) into a temporary folder. It predicts each forecast for the default split's test set, times
`score_followahead` on it pinned to one core (all three controllers on every sequence) and prints the time per
sequence (wall clock, and the process's CPU time, which a busy machine inflates less) and Markdown rows of
Table III (Area, Tracking time, Distance), overall over the set's frames.
--no-model skips the PathNet+GRU forecast (it needs the models extra, torch).
"""

import argparse
import tempfile
import time
from pathlib import Path

from benchmarks.common import pin_one_core
from realim.benchmark.prediction import Prediction
from realim.benchmark.protocol import load_protocol
from realim.followahead.table import CONTROLLERS
from realim.followahead.task import score_followahead
from realim.format.dataset import DatasetReader, open_dataset
from realim.models.baselines import predict_baseline
from realim.sim.synth import SynthConfig, synth_canonical


def forecasts(ds: DatasetReader, with_model: bool) -> dict[str, Prediction]:
    """The forecasts scored: the two numpy baselines and, if asked, the reference model."""
    protocol = load_protocol("realim-v1")
    out = {m: predict_baseline(m, ds, "default", "test", protocol) for m in ("cv", "kalman")}
    if with_model:
        from realim.models.checkpoint import reference_checkpoint
        from realim.models.predictor import predict_checkpoint

        out["pathnet+gru"] = predict_checkpoint(reference_checkpoint(), ds, "default", "test", protocol)
    return out


def main() -> None:
    """Print the timing and the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path)
    parser.add_argument("--no-model", action="store_true")
    args = parser.parse_args()
    core = pin_one_core()
    protocol = load_protocol("realim-v1")
    with tempfile.TemporaryDirectory() as tmp:
        ds = open_dataset(args.dataset or synth_canonical(Path(tmp) / "sim", SynthConfig(), progress=False))
        preds = forecasts(ds, not args.no_model)
        print(f"one core ({core}); default split, test set; protocol {protocol.name}\n")
        print("| forecast | controller | Area | Tracking time | Distance |\n|---|---|---|---|---|")
        timings = []
        for name, pred in preds.items():
            wall, cpu = time.perf_counter(), time.process_time()
            record = score_followahead(pred, ds, "default", "test", protocol)
            count = len(record["per_sequence"])
            timings.append(((time.perf_counter() - wall) / count, (time.process_time() - cpu) / count))
            for key, label in CONTROLLERS.items():
                f = record["overall"][key]
                distance = "n/a" if f["distance"] is None else f"{f['distance']:.3f}"
                print(f"| {name} | {label} | {f['area']:.3f} | {f['tracking_time']:.3f} | {distance} |")
        frames = record["frames"] / len(record["per_sequence"])
        print(f"\nsequences {', '.join(record['per_sequence'])}: {frames:.0f} frames each on average")
        times = ", ".join(f"{w:.1f} s wall / {c:.1f} s CPU" for w, c in timings)
        print(f"time per sequence (three controllers), per forecast: {times}")


if __name__ == "__main__":
    main()

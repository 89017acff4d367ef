"""The follow-ahead task score (issue 14): time per 4-minute sequence on one core (budget: 60 s), and Table III
on the default simulated dataset with cv, Kalman and the reference PathNet+GRU as forecasts.

Run: .venv/bin/python -m benchmarks.bench_followahead [--dataset DIR] [--no-model]
     .venv/bin/python -m benchmarks.bench_followahead --server [--dataset DIR] [--split S] [--set SET]

Without --dataset it simulates the default dataset (`realim synth` defaults: 5 buildings x 2 sequences x 4 min,
seed 0) into a temporary folder. It predicts each forecast for the default split's test set, times
`score_followahead` on it pinned to one core (all three controllers on every sequence) and prints the time per
sequence (wall clock, and the process's CPU time, which a busy machine inflates less) and Markdown rows of
Table III (Area, Tracking time, Distance), overall over the set's frames.
--no-model skips the PathNet+GRU forecast (it needs the models extra, torch).

--server times what the follow-ahead board adds to a worker's scoring of one file
(`realim.leaderboard.scoring.Scorer.score`), on one core, for a phase on every window of the set and for a hidden
phase (each served window alone), with the board off and on: the first file of a process (which drives the myopic
and ground-truth bounds too) and the next one (which copies them). The phase's truth is loaded before timing (once
per worker process).
"""

import argparse
import tempfile
import time
from pathlib import Path

from benchmarks.common import pin_one_core
from realim.benchmark.hidden import restrict_prediction
from realim.benchmark.prediction import Prediction, write_prediction
from realim.benchmark.protocol import load_protocol
from realim.followahead.table import CONTROLLERS
from realim.followahead.task import score_followahead
from realim.format.dataset import DatasetReader, open_dataset
from realim.leaderboard.models import Phase
from realim.leaderboard.scoring import Scorer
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


def server_cost(dataset: Path, split: str, set_name: str, folder: Path) -> None:
    """Print a worker's time per file with the follow-ahead board off and on (Markdown rows)."""
    ds = open_dataset(dataset)
    protocol = load_protocol("realim-v1")
    preds = {m: predict_baseline(m, ds, split, set_name, protocol) for m in ("cv", "kalman")}
    print("| phase | windows | follow-ahead frames | board | first file (s wall / CPU) | next file (s wall / CPU) "
          "| Tracking time: myopic / DP + cv / DP + truth |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for k, (hidden, board) in enumerate((h, b) for h in (False, True) for b in (False, True)):
        phase = Phase(id=k + 1, name=f"bench{k}", split=split, set_name=set_name, protocol=protocol.name,
                      hidden=hidden, private_share=0.5, followahead=board, max_upload_mb=256)  # fmt: skip
        scorer = Scorer(dataset, b"bench")
        ids = scorer.phase_set(phase).window_ids
        times, frames, tracking = [], 0, "-"
        for method, pred in preds.items():
            path = folder / f"{method}-{k}.npz"
            write_prediction(path, restrict_prediction(pred, ids))
            wall, cpu = time.perf_counter(), time.process_time()
            result = scorer.score(path, phase).result
            times.append(f"{time.perf_counter() - wall:.1f} / {time.process_time() - cpu:.1f}")
            if result.followahead and method == "cv":
                frames, overall = result.followahead["record"]["frames"], result.followahead["record"]["overall"]
                tracking = " / ".join(f"{overall[c]['tracking_time']:.3f}" for c in CONTROLLERS)
        kind = "hidden (served windows)" if hidden else "every window"
        cells = [kind, str(ids.size), str(frames or "-"), "on" if board else "off", *times, tracking]
        print("| " + " | ".join(cells) + " |")


def main() -> None:
    """Print the timing and the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path)
    parser.add_argument("--no-model", action="store_true")
    parser.add_argument("--server", action="store_true")
    parser.add_argument("--split", default="default")
    parser.add_argument("--set", dest="set_name", default="test")
    args = parser.parse_args()
    core = pin_one_core()
    protocol = load_protocol("realim-v1")
    with tempfile.TemporaryDirectory() as tmp:
        dataset = args.dataset or synth_canonical(Path(tmp) / "sim", SynthConfig(), progress=False)
        if args.server:
            print(f"one core ({core}); split {args.split}, set {args.set_name}; protocol {protocol.name}\n")
            server_cost(dataset, args.split, args.set_name, Path(tmp))
            return
        ds = open_dataset(dataset)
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

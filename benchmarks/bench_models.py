"""The reference models: inference latency and throughput, and their results in the paper's Table II layout.

Run:
    .venv/bin/python -m benchmarks.bench_models latency [--out runs/results/latency.json]
    .venv/bin/python -m benchmarks.bench_models table --dataset sim-im --checkpoints runs/seed0 [runs/seed1 ...]
        [--split default|FILE.json] [--set val] [--out FILE.json]
    .venv/bin/python -m benchmarks.bench_models show FILE.json

`latency` times one forecast (batch 1: PathNet + PoseNet, heatmaps and soft-argmax included, in inference
mode, from actor-frame inputs; building the local map is not included) on one core and one torch thread, for
`compact` as trained and as the inference copy prediction uses (batch norms folded), alternately in the same
run, and `paper`'s inference copy, and the batch-64 throughput; all medians, the batch-1 figure
as wall time and as the process's CPU time (which the other jobs of a shared machine inflate less).
`table` predicts and scores, on the split's test set (`--set val`: its val set, for choosing between models
without the test set), the baselines and every checkpoint found in the folder under the names docs/models.md
trains them to (rows whose checkpoint is missing are skipped), for all windows, the windows whose future turns,
and (Sim-IM) the turns within 2 m of a junction; with one folder per training seed a model's row is the mean
and sample standard deviation over the seeds; `--out` stores the figures of every run and `show` prints a
stored file again (docs/models.md's tables are that output).
"""

import argparse
import functools
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks.common import median_time, pin_one_core
from realim.benchmark.inputs import MapVariant
from realim.benchmark.prediction import Prediction
from realim.benchmark.protocol import Protocol, load_protocol
from realim.benchmark.score import ScoreRecord, Truth, load_truth, score_prediction
from realim.format.dataset import DatasetReader, open_dataset
from realim.io import atomic_file
from realim.models.baselines import predict_baseline
from realim.models.config import ModelKind, load_config
from realim.models.evaluation import near_places, subset, turning_windows
from realim.models.network import Forecaster, InputSpec, count_parameters
from realim.models.predictor import predict_checkpoint
from realim.sim.building import DEFAULT_BUILDINGS, make_building
from realim.sim.floorplan import PlaceKind
from realim.sim.synth import building_specs

# (row label, checkpoint file in --checkpoints or a baseline, map fed at prediction: None = the model's own)
ROWS: tuple[tuple[str, str, MapVariant | None], ...] = (
    ("TR", "tr-compact.pt", None),
    ("zero velocity", "zero", None),
    ("constant velocity", "cv", None),
    ("Kalman", "kalman", None),
    ("PathNet+TR", "pathnet-tr-compact.pt", None),
    ("PathNet+GRU", "pathnet-gru-compact.pt", None),
    ("PathNet+GRU, MSE path losses (the authors' code)", "pathnet-gru-compact-mse.pt", None),
    (
        "PathNet+GRU, MSE path losses, no refinement head or mirror images (shipped before)",
        "pathnet-gru-compact-last.pt",
        None,
    ),
    ("PathNet+GRU, one-hot labels (shipped before issue 12)", "pathnet-gru-compact-onehot.pt", None),
    ("PathNet+GRU, MSE path losses, trained on 12 buildings", "pathnet-gru-compact-wide.pt", None),
    ("TR, trained on the 5 default buildings", "tr-compact-five.pt", None),
    ("PathNet+GRU, trained on the 5 default buildings", "pathnet-gru-compact-five.pt", None),
    ("PathNet (partial), trained so", "pathnet-gru-compact-partial-map.pt", None),
    ("PathNet (unknown), trained so", "pathnet-gru-compact-unknown-map.pt", None),
    ("PathNet (partial), at test only", "pathnet-gru-compact.pt", MapVariant.PARTIAL),
    ("PathNet (unknown), at test only", "pathnet-gru-compact.pt", MapVariant.UNKNOWN),
    ("w/o L_col", "pathnet-gru-compact-no-collision.pt", None),
    ("w/o L_map", "pathnet-gru-compact-no-map-loss.pt", None),
)
JUNCTION_RADIUS_M = 2.0


def _forecaster(config: str) -> Forecaster:
    torch.manual_seed(0)
    return Forecaster(ModelKind.PATHNET_GRU, load_config(config), InputSpec.of(load_protocol("realim-v1"))).eval()


def _inputs(batch: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A walker's history (straight at 1.2 m/s, ending at the actor origin) and a corridor's local map."""
    t = torch.arange(-14, 1, dtype=torch.float32) * 0.2
    history = torch.zeros(batch, 15, 18, 3)
    history[..., 0] = 1.2 * t[None, :, None]
    history[..., 2] = 0.9
    local_map = torch.zeros(batch, 40, 40)
    local_map[:, 12:14, :] = local_map[:, 26:28, :] = 3.0
    return history, local_map


def _wall_and_cpu(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall and median process CPU time of `repeats` calls, seconds, each call timed both ways.

    On a shared machine the CPU time is what the call itself costs; the wall time adds waiting for the core.
    """
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def latency(out: Path | None) -> None:
    """Print (and store as JSON) batch-1 latency and batch-64 throughput, one core, one torch thread.

    `compact` as trained and as its inference copy (`Forecaster.for_inference`: batch norms folded), timed
    alternately in the same run so both see the same machine; `paper` as its inference copy.
    """
    core = pin_one_core()
    torch.set_num_threads(1)
    print(f"one core (#{core}), torch {torch.__version__}, {torch.get_num_threads()} thread\n")
    print("| model | parameters | batch 1, wall ms per forecast | batch 1, CPU ms | batch 64, forecasts/s |")
    print("|---|---|---|---|---|")
    plain = _forecaster("compact")
    rows: dict[str, tuple[Forecaster, int]] = {
        "compact, as trained": (plain, 300),
        "compact, inference copy": (plain.for_inference(), 300),
    }
    times: dict[str, dict[str, list[float]]] = {label: {"wall": [], "cpu": []} for label in rows}
    one, many = _inputs(1), _inputs(64)
    with torch.inference_mode():
        for model, _ in rows.values():
            model(*one)  # warm-up
        for _ in range(2):  # alternate, so a change in the machine's load hits both
            for label, (model, reps) in rows.items():
                t1, cpu1 = _wall_and_cpu(functools.partial(model, *one), reps // 2)
                times[label]["wall"].append(t1)
                times[label]["cpu"].append(cpu1)
        paper_trained = _forecaster("paper")
        paper = paper_trained.for_inference()
        paper_params = count_parameters(paper_trained)
        del paper_trained
        rows["paper, inference copy"] = (paper, 5)
        paper(*one)
        t1, cpu1 = _wall_and_cpu(functools.partial(paper, *one), 5)
        times["paper, inference copy"] = {"wall": [t1], "cpu": [cpu1]}
        record: dict[str, dict[str, float]] = {}
        for label, (model, reps) in rows.items():
            t64, _ = median_time(functools.partial(model, *many), max(3, reps // 20))
            wall, cpu = statistics.median(times[label]["wall"]), statistics.median(times[label]["cpu"])
            params = count_parameters(plain) if label.startswith("compact") else paper_params  # as trained
            record[label] = {"parameters": params, "wall_ms": 1e3 * wall, "cpu_ms": 1e3 * cpu,
                             "forecasts_per_s_batch64": 64 / t64}  # fmt: skip
            cells = f"{params:,} | {wall * 1e3:.2f} | {cpu * 1e3:.2f} | {64 / t64:,.0f}"
            print(f"| PathNet+GRU {label} | {cells} |")
    ratio = record["paper, inference copy"]["wall_ms"] / record["compact, inference copy"]["wall_ms"]
    print(f"\npaper / compact latency (inference copies): {ratio:.0f}x")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(out) as tmp:
            tmp.write_text(json.dumps({"torch": torch.__version__, "core": core, "rows": record}, indent=1) + "\n")


def _junctions(dataset: DatasetReader, truth: Truth) -> np.ndarray | None:
    """(W,) windows whose future passes within JUNCTION_RADIUS_M of a junction, or None without Sim-IM sources."""
    source = dataset.manifest.get("source", {})
    made = building_specs(int(source["buildings"]), int(source["seed"])) if source.get("kind") == "sim-im" else []
    specs = {(s.code, s.seed): s for s in [*DEFAULT_BUILDINGS, *made]}  # the seeded extras h6.. too
    out = np.zeros(truth.future.shape[0], dtype=bool)
    for s, seq_id in enumerate(truth.index.sequence_ids):
        sim = dataset.sequence(seq_id).manifest.get("source", {}).get("simulator")
        spec = specs.get((sim["building"], sim["building_seed"])) if sim else None
        if spec is None:
            return None
        building = make_building(spec.code, spec.seed, params=spec.params)
        places = building.places_of(PlaceKind.JUNCTION_L, PlaceKind.JUNCTION_T, PlaceKind.JUNCTION_X)
        sel = truth.seq_of_window == s
        out[sel] = near_places(truth.future[sel], np.array([p.xy_m for p in places]), JUNCTION_RADIUS_M)
    return out


def _predict(source: str, variant: MapVariant | None, folder: Path, ds: DatasetReader, split: str, set_name: str,
             protocol: Protocol) -> Prediction | None:  # fmt: skip
    if not source.endswith(".pt"):
        return predict_baseline(source, ds, split, set_name, protocol)
    path = folder / source
    return predict_checkpoint(path, ds, split, set_name, protocol, map_variant=variant) if path.is_file() else None


def _numbers(result: ScoreRecord, labels: tuple[str, ...]) -> dict[str, Any]:
    """The figures of one scored run that the tables show: path and pose error per horizon, collision rate."""
    pose = result["pose_mm"]
    return {
        "path_mm": {k: result["path_mm"][k] for k in labels},
        "pose_mm": None if pose is None else {k: pose[k] for k in labels},
        "collision_rate": result["collision_rate"]["prediction"],
    }


def table(dataset: Path, folders: list[Path], split: str, set_name: str, protocol_name: str, out: Path | None) -> None:
    """Print (and store as JSON, `show` prints it again) the results tables of one of the split's sets (`test`,
    or `val` to select models without touching the test set): all its windows, turning windows, turns at
    junctions. With several folders (one per training seed, the same file names in each) a trained model's
    row holds one run per folder; the baselines have no seed and run once."""
    protocol = load_protocol(protocol_name)
    ds = open_dataset(dataset)
    truth = load_truth(ds, split, set_name, protocol)
    turning = turning_windows(truth.history, truth.future, protocol)
    junction = _junctions(ds, truth)
    subsets: dict[str, np.ndarray] = {f"all {set_name} windows": np.ones(turning.size, dtype=bool), "turning": turning}
    if junction is not None:
        subsets[f"turning within {JUNCTION_RADIUS_M:g} m of a junction"] = turning & junction
    for name in [k for k, mask in subsets.items() if not mask.any()]:
        print(f"(no {name} windows in the {set_name} set)")
        del subsets[name]
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in subsets}
    labels = protocol.labels
    for label, source, variant in ROWS:
        runs: dict[str, list[dict[str, Any]]] = {name: [] for name in subsets}
        for folder in folders if source.endswith(".pt") else folders[:1]:
            pred = _predict(source, variant, folder, ds, split, set_name, protocol)
            if pred is None:
                print(f"(skipped {label} in {folder}: no {folder / source})")
                continue
            for name, mask in subsets.items():
                runs[name].append(
                    _numbers(score_prediction(*subset(pred, truth, mask), protocol, bootstrap_rounds=1), labels)
                )
        for name, found in runs.items():
            if found:
                rows[name].append({"method": label, "runs": found})
    record = {
        "split": split,
        "set": set_name,
        "protocol": protocol.name,
        "checkpoints": [str(f) for f in folders],
        "labels": list(labels),
        "tables": [
            {
                "title": f"{Path(split).stem} split, {set_name} set ({', '.join(truth.index.sequence_ids)}), {name}: "
                f"{int(subsets[name].sum())} windows, protocol {protocol.name}, mm",
                "rows": found,
            }
            for name, found in rows.items()
        ],
    }
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(out) as tmp:
            tmp.write_text(json.dumps(record, indent=1) + "\n")
    show(record)


def _cell(values: list[float | None], scale: float = 1.0, digits: int = 1) -> str:
    """One figure, or the mean and sample standard deviation of several runs' (seeds'), as "mean ± sd"."""
    known = [v * scale for v in values if v is not None]
    if not known:
        return "n/a"
    if len(known) == 1:
        return f"{known[0]:.{digits}f}"
    return f"{statistics.fmean(known):.{digits}f} ± {statistics.stdev(known):.{digits}f}"


def show(record: dict[str, Any]) -> None:
    """Print stored results tables (what `table --out` wrote); several runs of a row show as mean ± sd."""
    labels = record["labels"]
    head = "| method | runs | " + " | ".join([f"path {k}" for k in labels] + [f"pose {k}" for k in labels])
    for t in record["tables"]:
        print(f"\n{t['title']}\n")
        print(head + " | collisions, % |")
        print("|---" * (2 * len(labels) + 3) + "|")
        for row in t["rows"]:
            runs = row["runs"]
            path = [_cell([r["path_mm"][k] for r in runs]) for k in labels]
            pose = [_cell([r["pose_mm"][k] if r["pose_mm"] else None for r in runs]) for k in labels]
            collisions = _cell([r["collision_rate"] for r in runs], scale=100.0)
            print(f"| {row['method']} | {len(runs)} | " + " | ".join(path + pose) + f" | {collisions} |")


def main() -> None:
    """Dispatch to `latency`, `table` or `show`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    lat = sub.add_parser("latency")
    lat.add_argument("--out", type=Path, help="store the figures (JSON)")
    t = sub.add_parser("table")
    t.add_argument("--dataset", type=Path, required=True)
    t.add_argument(
        "--checkpoints",
        type=Path,
        nargs="+",
        required=True,
        help="folder of the trained checkpoints; several: one per training seed, same file names",
    )
    t.add_argument("--split", default="default")
    t.add_argument("--set", dest="set_name", default="test", choices=("test", "val"))
    t.add_argument("--protocol", default="realim-v1")
    t.add_argument("--out", type=Path, help="store the tables (JSON)")
    sh = sub.add_parser("show")
    sh.add_argument("file", type=Path, help="a file `table --out` stored")
    args = parser.parse_args()
    if args.what == "latency":
        latency(args.out)
    elif args.what == "table":
        table(args.dataset, args.checkpoints, args.split, args.set_name, args.protocol, args.out)
    else:
        show(json.loads(args.file.read_text()))


if __name__ == "__main__":
    main()

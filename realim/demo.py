"""The README's main job, end to end on the embedded default: simulate, validate, summarise, predict, score."""

from collections.abc import Callable
from pathlib import Path

from realim.dataset import open_dataset
from realim.errors import FormatError
from realim.info import format_summaries, summarize
from realim.io import save_json
from realim.models.baselines import predict_baseline
from realim.prediction import write_prediction
from realim.protocol import load_protocol
from realim.score import format_table, score_file
from realim.sim.synth import SynthConfig, synth_canonical
from realim.validate import validate_path

DEMO_CONFIG = SynthConfig(buildings=5, sequences_per_building=2, minutes=1.0, seed=0)
DEMO_BASELINES = ("cv", "kalman")


def run_demo(out: Path, *, echo: Callable[[str], None] = print) -> None:
    """Run every step of the demo into `out`, reusing what an earlier run left there.

    Raises:
        FormatError: a dataset left at `out` by something else is invalid (it is never overwritten).
    """
    dataset = out / "sim-im"
    if dataset.exists():
        problems = validate_path(dataset)
        if problems:
            msg = f"{dataset}: exists but is not a valid dataset ({problems[0]}); remove it or pass another --out"
            raise FormatError(msg)
        echo(f"[1/4] reusing the simulated dataset at {dataset}")
    else:
        echo(f"[1/4] simulating {DEMO_CONFIG.buildings} buildings x {DEMO_CONFIG.sequences_per_building} sequences "
             f"x {DEMO_CONFIG.minutes:g} min into {dataset}")  # fmt: skip
        synth_canonical(dataset, DEMO_CONFIG)
    echo(f"[2/4] validating {dataset}")
    problems = validate_path(dataset)
    for problem in problems:
        echo(f"  invalid: {problem}")
    if problems:
        msg = f"{dataset}: {len(problems)} problems"
        raise FormatError(msg)
    echo("  valid: schemas, checksums and arrays of every sequence")
    echo(f"[3/4] summary of {dataset}")
    echo(format_summaries(summarize(dataset)))
    protocol = load_protocol("realim-v1")
    ds = open_dataset(dataset)
    echo(f"[4/4] baselines on the default split's test set, protocol {protocol.name}")
    for method in DEMO_BASELINES:
        path, json_path = out / f"{method}.npz", out / f"{method}-score.json"
        if not path.exists():
            write_prediction(path, predict_baseline(method, ds, "default", "test", protocol))
        result = score_file(path, ds, "default", "test", protocol)
        if not json_path.exists():
            save_json(json_path, result)
        echo(format_table(result))
        echo(f"  predictions {path}, scores {json_path}")

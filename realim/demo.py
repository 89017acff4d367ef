"""The README's main job, end to end on the embedded default: simulate, validate, summarise."""

from collections.abc import Callable
from pathlib import Path

from realim.errors import FormatError
from realim.info import format_summaries, summarize
from realim.sim.synth import SynthConfig, synth_canonical
from realim.validate import validate_path

DEMO_CONFIG = SynthConfig(buildings=5, sequences_per_building=2, minutes=1.0, seed=0)


def run_demo(out: Path, *, echo: Callable[[str], None] = print) -> None:
    """Run every step of the demo into `out`, reusing a valid dataset an earlier run left there.

    Raises:
        FormatError: a dataset left at `out` by something else is invalid (it is never overwritten).
    """
    dataset = out / "sim-im"
    if dataset.exists():
        problems = validate_path(dataset)
        if problems:
            msg = f"{dataset}: exists but is not a valid dataset ({problems[0]}); remove it or pass another --out"
            raise FormatError(msg)
        echo(f"[1/3] reusing the simulated dataset at {dataset}")
    else:
        echo(f"[1/3] simulating {DEMO_CONFIG.buildings} buildings x {DEMO_CONFIG.sequences_per_building} sequences "
             f"x {DEMO_CONFIG.minutes:g} min into {dataset}")  # fmt: skip
        synth_canonical(dataset, DEMO_CONFIG)
    echo(f"[2/3] validating {dataset}")
    problems = validate_path(dataset)
    for problem in problems:
        echo(f"  invalid: {problem}")
    if problems:
        msg = f"{dataset}: {len(problems)} problems"
        raise FormatError(msg)
    echo("  valid: schemas, checksums and arrays of every sequence")
    echo(f"[3/3] summary of {dataset}")
    echo(format_summaries(summarize(dataset)))

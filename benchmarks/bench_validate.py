"""`realim validate` of an hour of data (budget: under 5 s), median of 3 runs.

Run: .venv/bin/python -m benchmarks.bench_validate [--repeats 3] [--dataset DIR]

Without --dataset it first simulates one hour (5 buildings x 3 sequences x 4 min) into a temporary folder;
only the validation is timed: checksums of every file, schemas and every array check, in-process and as a
command in a subprocess.
"""

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.common import median_time, pin_one_core
from realim.format.validate import validate_path
from realim.sim.synth import SynthConfig, synth_canonical


def main() -> None:
    """Print the median validation time of an hour of simulated data."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--dataset", type=Path, help="Validate this dataset instead of simulating one hour.")
    args = parser.parse_args()
    core = pin_one_core()
    with tempfile.TemporaryDirectory() as tmp:
        dataset = args.dataset or synth_canonical(
            Path(tmp) / "hour", SynthConfig(buildings=5, sequences_per_building=3, minutes=4.0), progress=False
        )
        files = [p for p in dataset.rglob("*") if p.is_file()]
        size_mb = sum(p.stat().st_size for p in files) / 1e6
        library_s, problems = median_time(lambda: validate_path(dataset), args.repeats)
        if problems:
            msg = f"dataset is not valid: {problems[0]}"
            raise SystemExit(msg)
        command_s, _ = median_time(
            lambda: subprocess.run([sys.executable, "-m", "realim", "validate", str(dataset)], check=True,
                                   capture_output=True),
            args.repeats,
        )  # fmt: skip
    print(f"validate, {len(files)} files, {size_mb:.0f} MB, one core (cpu {core}), median of {args.repeats}:")
    print(f"  library call   {library_s:6.2f} s")
    print(f"  realim command {command_s:6.2f} s   (budget 5 s)")


if __name__ == "__main__":
    main()

"""`realim synth` of one 4-minute sequence on one core (budget: at most 10 s), median of 3 runs.

Run: .venv/bin/python -m benchmarks.bench_synth [--repeats 3] [--minutes 4]

Times the library call the command makes (building, cloud, walk, gait, robot, writing), plus the whole
command in a subprocess (Python start-up and imports included).
"""

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import median_time, pin_one_core
from realim.sim.synth import SynthConfig, synth_canonical


def main() -> None:
    """Print the median time of synthesising one sequence, in-process and as a command."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--minutes", type=float, default=4.0)
    args = parser.parse_args()
    core = pin_one_core()
    config = SynthConfig(buildings=1, sequences_per_building=1, minutes=args.minutes, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        runs = iter(range(1000))

        def once() -> Path:
            return synth_canonical(Path(tmp) / f"run{next(runs)}", config, progress=False)

        library_s, _ = median_time(once, args.repeats)

        def command() -> None:
            out = Path(tmp) / f"cmd{time.monotonic_ns()}"
            subprocess.run([sys.executable, "-m", "realim", "synth", "canonical", str(out), "--buildings", "1",
                            "--sequences", "1", "--minutes", str(args.minutes), "--quiet"], check=True,
                           capture_output=True)  # fmt: skip
            shutil.rmtree(out)

        command_s, _ = median_time(command, args.repeats)
    print(f"synth, 1 sequence x {args.minutes:g} min at 30 Hz, one core (cpu {core}), median of {args.repeats}:")
    print(f"  library call   {library_s:6.2f} s")
    print(f"  realim command {command_s:6.2f} s   (budget 10 s)")


if __name__ == "__main__":
    main()

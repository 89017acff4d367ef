"""`realim convert-batch` on a local Dask cluster: recordings converted per minute with 1 and 2 worker processes.

Run: .venv/bin/python -m benchmarks.bench_convert_batch [--minutes 0.5] [--recordings 4] [--workers 1 2] [--repeats 1]

The recording is bench_convert's (default rig jiang2024 at its real resolutions, simulated once into
$REALIM_CACHE/bench-convert/<minutes>min and reused); the batch lists it `--recordings` times under different
sequence ids (folders of links to the same files, so every task does the same work). Each run is the whole
`realim convert-batch` command in a fresh process: the cluster's start and stop, the conversions and the
dataset's assembly; the page cache is warm (the bags read once first). The CPU seconds are the command's and
those of its cluster's processes (each waited for when the cluster stops).
"""

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

import yaml

from benchmarks.bench_convert import cache_dir, ensure_recording, iterate_all
from benchmarks.common import run_process
from realim.converters.convert import find_recording


def write_batch(folder: Path, rec: Path, count: int) -> Path:
    """A recordings list of `count` recording folders, each of links to the files of `rec`."""
    entries = []
    for k in range(count):
        seq_id = f"b{k}_f1_seq1"
        (folder / seq_id).mkdir()
        for p in rec.iterdir():
            if p.name != "truth":
                (folder / seq_id / p.name).symlink_to(p)
        entries.append({"id": seq_id, "folder": seq_id})
    path = folder / "recordings.yaml"
    path.write_text(yaml.safe_dump({"recordings": entries}, sort_keys=False), encoding="utf-8")
    return path


def main() -> None:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=0.5)
    parser.add_argument("--recordings", type=int, default=4)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    rec = ensure_recording(cache_dir(args.minutes), args.minutes)
    iterate_all(find_recording(rec)[0])  # warm the page cache
    load = os.getloadavg()[0]
    walls: dict[int, tuple[float, float]] = {}  # workers -> (wall s, CPU s of the command and its processes)
    with tempfile.TemporaryDirectory() as tmp:
        listing = write_batch(Path(tmp), rec, args.recordings)
        for workers in args.workers:
            runs = []
            for k in range(args.repeats):
                out = Path(tmp) / f"ds-{workers}-{k}"
                command = [sys.executable, "-m", "realim", "convert-batch", str(listing), "-o", str(out), "--quiet"]
                runs.append(run_process([*command, "--workers", str(workers)]))
            walls[workers] = statistics.median(r.wall_s for r in runs), statistics.median(r.cpu_s for r in runs)
    print(
        f"convert-batch of {args.recordings} recordings of {args.minutes:g} min (rig jiang2024), local cluster, "
        f"{len(os.sched_getaffinity(0))} cores, median of {args.repeats}; load average at the start {load:.2f}"
    )
    for workers, (wall, cpu) in walls.items():
        rate = args.recordings / wall * 60.0
        label = f"{workers} worker{'s' if workers > 1 else ''}"
        print(f"  {label:10s} {wall:7.2f} s ({cpu:6.1f} CPU s)   {rate:6.2f} recordings/min")


if __name__ == "__main__":
    main()

"""`realim convert` of a default simulated recording on 2 cores: real-time factor, ratio to merely iterating
the bag's messages, peak memory, accuracy against truth, and `--jobs` over several recordings.

Run: .venv/bin/python -m benchmarks.bench_convert [--minutes 4] [--repeats 3] [--recording DIR]

The recording (default rig jiang2024 at its real resolutions, default detector noise) is simulated once into
DIR (default $REALIM_CACHE/bench-convert or ~/.cache/realim/bench-convert) and reused. Budgets (issue 15): at
least 20x faster than real time, within 3x of iterating every message of the bag (wall time, 2 cores), peak memory
under 2 GB. On a loaded machine the wall times say little; the CPU line gives the floor on 2 idle cores.
Iterating (with realim's reader, and with rosbags' AnyReader) and converting are timed in the same run;
converting runs as the `realim convert` command in a fresh process, whose own peak resident memory is read with
os.wait4 (the simulator's processes that made the recording are not counted). The medians are warm (the bags
in the page cache, as a second conversion finds them); one cold conversion and one cold iteration follow, with
the page cache dropped first where the kernel allows it.
"""

import argparse
import json
import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import ProcessRun, drop_page_cache, median_time, run_process
from realim.converters.convert import find_recording
from realim.raw.bags import Recording
from realim.roundtrip import compare_folders
from realim.sim.recording import RawConfig, synth_raw
from realim.sim.synth import SynthConfig


def cache_dir(minutes: float) -> Path:
    """Where the benchmark's recording is kept between runs."""
    root = os.environ.get("REALIM_CACHE") or Path(os.environ.get("XDG_CACHE_HOME", "~/.cache")) / "realim"
    return Path(root).expanduser() / "bench-convert" / f"{minutes:g}min"


def ensure_recording(folder: Path, minutes: float) -> Path:
    """The recording folder, simulated first if absent (prints how long that took)."""
    if not folder.exists():
        t0 = time.perf_counter()
        config = SynthConfig(buildings=1, sequences_per_building=1, minutes=minutes, seed=0)
        synth_raw(folder, config, RawConfig(workers=2), progress=True)
        print(f"simulated {minutes:g} min of raw recording in {time.perf_counter() - t0:.0f} s (2 processes)")
    return next(p for p in sorted(folder.iterdir()) if p.is_dir())


def iterate_all(bags: list[Path]) -> int:
    """Read every message of the bags once (the baseline: no decoding)."""
    with Recording(bags) as rec:
        return sum(1 for _ in rec.messages(rec.topics))


def iterate_rosbags(bags: list[Path]) -> int:
    """Read every message once through rosbags' AnyReader (a second baseline, independent of realim's reader)."""
    from rosbags.highlevel import AnyReader

    with AnyReader(bags) as reader:
        return sum(1 for _ in reader.messages())


def iterate_decoded(bags: list[Path]) -> int:
    """Read and deserialise every message once (what `rosbag`'s read_messages gives a user)."""
    with Recording(bags) as rec:
        return sum(1 for m in rec.messages(rec.topics) if rec.deserialize(m) is not None)


def cpu_s(who: int) -> float:
    """User + system CPU seconds of this process (RUSAGE_SELF) or its finished children (RUSAGE_CHILDREN)."""
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def convert_command(inputs: list[str], out: Path, extra: list[str]) -> ProcessRun:
    """Run `realim convert` in a fresh process, measuring that process alone."""
    return run_process([sys.executable, "-m", "realim", "convert", *inputs, "-o", str(out), "--quiet", *extra])


def main() -> None:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=4.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--recording", type=Path, default=None)
    args = parser.parse_args()
    rec = ensure_recording(args.recording or cache_dir(args.minutes), args.minutes)
    bags, db = find_recording(rec)
    size_gb = sum(b.stat().st_size for b in bags) / 1e9
    duration = float(json.loads((rec / "recording.json").read_text())["duration_s"])
    iterate_all(bags)  # warm the page cache, as the conversions below find it
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        cpu0 = cpu_s(resource.RUSAGE_SELF)
        iterate_s, count = median_time(lambda: iterate_all(bags), args.repeats)
        iterate_cpu = (cpu_s(resource.RUSAGE_SELF) - cpu0) / args.repeats
        rosbags_s, _ = median_time(lambda: iterate_rosbags(bags), args.repeats)
        decoded_s, _ = median_time(lambda: iterate_decoded(bags), args.repeats)
        inputs = [*map(str, bags), "--rtabmap", str(db)]
        runs = [convert_command(inputs, Path(tmp) / f"c{k}", []) for k in range(args.repeats)]
        convert_s, convert_cpu = statistics.median(r.wall_s for r in runs), statistics.median(r.cpu_s for r in runs)
        load_after = os.getloadavg()[0]
        dropped = drop_page_cache()
        cold = convert_command(inputs, Path(tmp) / "cold", [])
        drop_page_cache()
        t0 = time.perf_counter()
        iterate_all(bags)
        iterate_cold_s = time.perf_counter() - t0
        accuracy = compare_folders(Path(tmp) / "c0", rec / "truth")
        jobs_dir = Path(tmp) / "jobs"
        jobs_dir.mkdir()
        for name in ("a_f1_seq1", "b_f1_seq2"):  # two recordings: links to the same files
            (jobs_dir / name).mkdir()
            for p in [*bags, db]:
                (jobs_dir / name / p.name).symlink_to(p)
        pair = [str(jobs_dir / n) for n in ("a_f1_seq1", "b_f1_seq2")]
        one = convert_command(pair, Path(tmp) / "j1", ["--jobs", "1"]).wall_s
        two = convert_command(pair, Path(tmp) / "j2", ["--jobs", "2"]).wall_s
        shutil.rmtree(jobs_dir)
    print(
        f"convert of {duration:.0f} s of raw recording ({size_gb:.2f} GB of bags, {count} messages), 2 cores, "
        f"median of {args.repeats}:"
    )
    print(f"  load average at the start  {load:7.2f}     ({load_after:.2f} after the conversions; 2 cores)")
    print(f"  iterate every message      {iterate_s:7.2f} s   ({iterate_cpu:.2f} CPU s)")
    print(f"  iterate, rosbags AnyReader {rosbags_s:7.2f} s")
    print(f"  iterate + deserialise      {decoded_s:7.2f} s")
    print(f"  realim convert (command)   {convert_s:7.2f} s   = {duration / convert_s:5.1f}x real time (budget >= 20x)")
    print(f"  convert CPU (user+sys)     {convert_cpu:7.2f} s   (>= {convert_cpu / 2:.1f} s wall on 2 cores)")
    print(f"  convert / iterate          {convert_s / iterate_s:7.2f}     (budget <= 3)")
    floor = convert_cpu / 2 / iterate_cpu  # every core busy with the conversion, and nothing else
    print(f"  convert CPU / 2 / iterate CPU {floor:4.2f}     (the ratio on 2 idle cores at best)")
    print(f"  convert / iterate rosbags  {convert_s / rosbags_s:7.2f}")
    print(f"  convert / iterate+decode   {convert_s / decoded_s:7.2f}")
    print(f"  peak memory (RSS)          {max(r.peak_rss_mb for r in runs):7.0f} MB  (budget < 2048 MB; the convert "
          "process alone)")  # fmt: skip
    cold_note = "page cache dropped" if dropped else "page cache NOT dropped (not allowed here)"
    print(
        f"  cold: convert {cold.wall_s:.2f} s, iterate {iterate_cold_s:.2f} s ({cold_note}); the lines above are warm"
    )
    print(f"  2 recordings, --jobs 1     {one:7.2f} s")
    print(f"  2 recordings, --jobs 2     {two:7.2f} s")
    a = accuracy
    print(
        f"accuracy against truth: MPJPE {a.mpjpe_mm:.1f} mm, root-relative {a.root_relative_mpjpe_mm:.1f} mm, "
        f"root path {a.root_path_mm:.1f} mm (p95 {a.root_path_p95_mm:.1f})"
    )
    print(
        f"  robot <= {a.robot_position_max_mm:.1f} mm / {a.robot_heading_max_deg:.2f} deg, map "
        f"{100 * a.map_occupied_agreement:.1f} % of occupied cells within a cell, coverage {a.coverage:.2f}"
    )
    print("  per joint (mm): " + ", ".join(f"{k} {v:.0f}" for k, v in a.mpjpe_per_joint_mm.items()))


if __name__ == "__main__":
    main()

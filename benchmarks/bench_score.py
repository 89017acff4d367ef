"""`realim score` on 10,000 windows (budget: under 1 s end to end) and the window index of a 4-minute sequence
(budget: under 1 s), medians.

Run: .venv/bin/python -m benchmarks.bench_score [--repeats 5]

Simulates 9 sequences of 4 minutes (5 buildings) into a temporary folder, writes a split whose test set holds
enough of them for 10,000 windows, predicts constant velocity, then times the whole `realim score` command
(Python start-up, validation of the file, ground truth, every metric, the bootstrap, the table) twice over:
cold (the kernel's page cache dropped, where allowed, and realim's track cache empty: each sequence is resampled
from human.npz) and warm (both filled by an earlier run). The window index is timed without the cache
(resampling from human.npz) and with it.
"""

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

from benchmarks.common import drop_page_cache, median_time, pin_one_core, run_process
from realim.benchmark.prediction import write_prediction
from realim.benchmark.protocol import load_protocol
from realim.benchmark.windows import build_index
from realim.format.dataset import Split, open_dataset
from realim.format.sequence import SequenceReader
from realim.models.baselines import predict_baseline
from realim.sim.synth import SynthConfig, synth_canonical

TARGET_WINDOWS = 10_000


def main() -> None:
    """Print the median times."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    core = pin_one_core()
    protocol = load_protocol("realim-v1")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        os.environ["REALIM_CACHE"] = str(root / "cache-setup")  # the set-up below fills no cache the runs see
        dataset = synth_canonical(root / "sim", SynthConfig(buildings=5, sequences_per_building=2, minutes=4.0),
                                  progress=False)  # fmt: skip
        ds = open_dataset(dataset)
        readers = list(ds.sequences())
        test, count = [], 0
        for reader in readers:
            test.append(reader.id)
            count += len(build_index([reader], protocol))
            if count >= TARGET_WINDOWS:
                break
        split_file = root / "bench-split.json"
        split_file.write_text(json.dumps(Split("bench", {"test": tuple(test)}).to_json()))
        pred = predict_baseline("cv", ds, str(split_file), "test", protocol)
        write_prediction(root / "cv.npz", pred)
        n = pred.window_ids.size
        command = [sys.executable, "-m", "realim", "score", str(root / "cv.npz"), "--dataset", str(dataset),
                   "--split", str(split_file)]  # fmt: skip
        cold, dropped = [], True
        for k in range(args.repeats):
            dropped = drop_page_cache() and dropped
            cold.append(run_process(command, env={**os.environ, "REALIM_CACHE": str(root / f"cache-cold{k}")}))
        warm_env = {**os.environ, "REALIM_CACHE": str(root / "cache-warm")}
        run_process(command, env=warm_env)  # fills the track cache and the page cache
        warm = [run_process(command, env=warm_env) for _ in range(args.repeats)]
        first = readers[0].path
        # fresh readers each time, so human.npz is read from disk, not from the reader's memory
        cold_s, index = median_time(lambda: build_index([SequenceReader(first)], protocol, cache=False), args.repeats)
        warm_s, _ = median_time(lambda: build_index([SequenceReader(first)], protocol, cache=True), args.repeats)
    print(f"one core (cpu {core}), median of {args.repeats}:")
    cold_note = "page cache dropped, track cache empty" if dropped else "track cache empty; page cache NOT dropped"
    for name, runs, note in (("cold", cold, cold_note), ("warm", warm, "page and track caches filled")):
        wall = statistics.median(r.wall_s for r in runs)
        peak = max(r.peak_rss_mb for r in runs)
        print(f"  realim score, {n} windows, whole command, {name}: {wall:6.3f} s, peak RSS {peak:.0f} MB ({note})")
    print("  (budget 1 s)")
    print(f"  window index, one 4-min sequence ({len(index)} windows): {cold_s:6.3f} s uncached, "
          f"{warm_s:6.3f} s cached   (budget 1 s)")  # fmt: skip


if __name__ == "__main__":
    main()

"""The numpy baselines on the default simulated dataset, in the paper's Table II layout.

Run: .venv/bin/python -m benchmarks.bench_baselines [--protocol realim-v1] [--dataset DIR]

Without --dataset it simulates the default dataset (`realim synth` defaults: 5 buildings x 2 sequences x
4 min, seed 0) into a temporary folder. For each split of the dataset (default, cross-building) it predicts
zero velocity, constant velocity and the Kalman filter (tuned on train) for the test set, scores them and
prints Markdown tables of path and pose errors (mm) at every horizon, with the collision rate.
"""

import argparse
import tempfile
from pathlib import Path

from realim.benchmark.protocol import load_protocol
from realim.benchmark.score import load_truth, score_prediction
from realim.format.dataset import open_dataset
from realim.models.baselines import predict_baseline
from realim.sim.synth import SynthConfig, synth_canonical

METHODS = ("zero", "cv", "kalman")


def main() -> None:
    """Print one table per split."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="realim-v1")
    parser.add_argument("--dataset", type=Path)
    args = parser.parse_args()
    protocol = load_protocol(args.protocol)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.dataset or synth_canonical(Path(tmp) / "sim", SynthConfig(), progress=False)
        ds = open_dataset(path)
        for split in ds.split_names:
            truth = load_truth(ds, split, "test", protocol)
            labels = protocol.labels
            print(f"\n{split} split, test set ({', '.join(truth.index.sequence_ids)}), {len(truth.index)} windows, "
                  f"protocol {protocol.name}\n")  # fmt: skip
            print("| method | " + " | ".join(f"path {lab}" for lab in labels) + " | "
                  + " | ".join(f"pose {lab}" for lab in labels) + " | collisions |")  # fmt: skip
            print("|---" * (2 * len(labels) + 2) + "|")
            for method in METHODS:
                result = score_prediction(predict_baseline(method, ds, split, "test", protocol), truth, protocol)
                cells = [f"{result['path_mm'][lab]:.1f}" for lab in labels]
                pose = result["pose_mm"] or {}
                cells += [f"{pose.get(lab) or float('nan'):.1f}" for lab in labels]
                print(f"| {method} | " + " | ".join(cells) + f" | {result['collision_rate']['prediction']:.1%} |")


if __name__ == "__main__":
    main()

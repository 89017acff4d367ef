"""What the default Sim-IM dataset looks like: per sequence, the guarantees and the robot's follow-ahead figures.

Run: .venv/bin/python -m benchmarks.bench_world [--minutes 4] [--sequences 2]

Simulates the default 5 buildings (in a temporary folder) and prints one Markdown row per sequence: distance
walked, top speed, the person's least clearance, the robot's least clearance, how often the robot is
1.5-2.5 m ahead, how often the person is in its rear camera's view (line of sight included), styles.
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from realim.format.dataset import open_dataset
from realim.sim.synth import SynthConfig, synth_canonical


def main() -> None:
    """Print the table of docs/sim/README.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=4.0)
    parser.add_argument("--sequences", type=int, default=2)
    args = parser.parse_args()
    config = SynthConfig(buildings=5, sequences_per_building=args.sequences, minutes=args.minutes)
    with tempfile.TemporaryDirectory() as tmp:
        ds = open_dataset(synth_canonical(Path(tmp) / "sim", config, progress=False))
        print("| sequence | actor | walked m | top speed m/s | person clearance min m | robot clearance min m "
              "| robot 1.5-2.5 m ahead | person in rear view | styles |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|---|")
        in_view = []
        for reader in ds.sequences():
            h, r, grid, sim = reader.human, reader.robot, reader.grid, reader.meta.report["sim"]
            xy = h.root_map[:, :2].astype(np.float64)
            speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.diff(h.t)
            in_view.append(sim["person_in_rear_view_fraction"])
            print(f"| {reader.id} | {reader.meta.actor} | {np.linalg.norm(np.diff(xy, axis=0), axis=1).sum():.0f} "
                  f"| {speed.max():.2f} | {grid.clearance_at(xy).min():.2f} "
                  f"| {grid.clearance_at(r.T_map_base[:, :2, 3]).min():.2f} "
                  f"| {sim['robot_lead_m']['within_1.5_2.5']:.1%} | {sim['person_in_rear_view_fraction']:.1%} "
                  f"| {', '.join(reader.meta.styles)} |")  # fmt: skip
        print(f"\nperson in rear view: mean {np.mean(in_view):.1%}, min {np.min(in_view):.1%}")


if __name__ == "__main__":
    main()

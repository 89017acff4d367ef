"""Time to simulate a 4-minute walk and its follow-ahead robot on a 60 m x 40 m floor (median of 3 runs).

Also prints what the runs look like (the figures in docs/sim/walkers-and-robot.md).
Run: .venv/bin/python -m benchmarks.bench_walker_robot
"""

import time

import numpy as np

from benchmarks.common import pin_one_core
from realim.format.maps import OccupancyGrid
from realim.format.sequence import RobotTrack
from realim.sim.planner import grid_from_boxes
from realim.sim.robot import person_in_view, person_reversals, simulate_robot
from realim.sim.walker import StyleCode, Walk, simulate_walk, stationary

DURATION_S = 240.0
RUNS = 3


def floor() -> OccupancyGrid:
    """A 60 m x 40 m floor at 0.05 m: a ladder of 2 m corridors (one 1.6 m), three halls behind 1.2 m doors."""
    corridors = [(0.0, 60.0, 4.0, 6.0), (0.0, 60.0, 19.0, 21.0), (0.0, 60.0, 34.0, 36.0)]
    rungs = [(x, x + 2.0, 4.0, 36.0) for x in (2.0, 18.0, 40.0, 56.0)] + [(29.2, 30.8, 6.0, 19.0)]
    halls = [(6.0, 16.0, 8.0, 17.0), (44.0, 54.0, 22.0, 32.0), (22.0, 36.0, 23.0, 32.0)]
    doors = [(10.0, 11.2, 6.0, 8.0), (10.0, 11.2, 17.0, 19.0), (48.0, 49.2, 21.0, 22.0), (48.0, 49.2, 32.0, 34.0),
             (28.0, 29.2, 21.0, 23.0)]  # fmt: skip
    pillars = [(10.5, 11.5, 12.0, 13.0), (28.5, 29.5, 27.0, 28.0), (48.0, 49.0, 26.5, 27.5)]
    return grid_from_boxes(corridors + rungs + halls + doors, pillars)


def figures(grid: OccupancyGrid, walk: Walk, robot: RobotTrack) -> dict[str, float]:
    """What one run looks like: the walker's speed, standing time, styles and U-turns; how the robot follows."""
    still = stationary(walk)
    speed = np.linalg.norm(np.diff(walk.root_xy_m, axis=0), axis=1) * walk.rate_hz
    robot_xy = robot.T_map_base[:, :2, 3]
    gap = np.linalg.norm(robot_xy - walk.root_xy_m, axis=1)
    minutes = walk.t_s[-1] / 60.0
    return {
        "walking speed, mean (m/s)": float(speed[~still[1:]].mean()),
        "standing (share of frames)": float(still.mean()),
        **{f"style {s.name.lower()} (share)": float(np.mean(walk.style == s)) for s in StyleCode},
        "U-turns per minute": len(person_reversals(walk)) / minutes,
        "root clearance, min (m)": float(grid.clearance_at(walk.root_xy_m).min()),
        "robot 1.5-2.5 m ahead (share of moving frames)": float(((gap >= 1.5) & (gap <= 2.5))[~still].mean()),
        "person in rear view (share)": float(person_in_view(robot, walk, grid=grid).mean()),
        "robot-person distance, min (m)": float(gap.min()),
        "robot clearance, min (m)": float(grid.clearance_at(robot_xy).min()),
    }


def main() -> None:
    """Print the median walk, robot and total times, and the runs' figures (mean and range)."""
    pin_one_core()
    grid = floor()
    grid.clearance_field()  # cached on the grid; the building generator computes it once per floor
    walk_s, robot_s, runs = [], [], []
    for seed in range(RUNS):
        t0 = time.perf_counter()
        walk = simulate_walk(grid, DURATION_S, np.random.default_rng(seed))
        t1 = time.perf_counter()
        robot = simulate_robot(walk, grid, np.random.default_rng(seed))
        t2 = time.perf_counter()
        walk_s.append(t1 - t0)
        robot_s.append(t2 - t1)
        runs.append(figures(grid, walk, robot))
    print(f"floor {grid.shape[1]}x{grid.shape[0]} cells at {grid.resolution_m} m, walk {DURATION_S:.0f} s "
          f"at {walk.rate_hz:.0f} Hz, seeds 0-{RUNS - 1}")  # fmt: skip
    print(f"walk  median {np.median(walk_s):.3f} s  runs {', '.join(f'{t:.3f}' for t in walk_s)}")
    print(f"robot median {np.median(robot_s):.3f} s  runs {', '.join(f'{t:.3f}' for t in robot_s)}")
    print(f"total median {np.median(np.add(walk_s, robot_s)):.3f} s")
    for name in runs[0]:
        values = [run[name] for run in runs]
        print(f"{name:48s} {np.mean(values):7.3f}  ({min(values):.3f}-{max(values):.3f})")


if __name__ == "__main__":
    main()

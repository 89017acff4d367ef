"""Time to pose a 4-minute walk at 30 Hz with the procedural gait (median of 3 runs, one core).

Run: .venv/bin/python -m benchmarks.bench_gait [--repeats 3] [--capture /work/shared/data/mocap-walk-bandai]

The walk turns, changes speed, pauses three times and side-steps for 20 s. With `--capture DIR` it also
prints the time to retarget the dataset-2 "walk_normal" takes onto the same walk, and the comparison with
real capture of docs/sim/gait.md: each take against the gait of a body fitted to it, walked straight at the
take's speed (mean over takes), and the default actor's proportions.
"""

import argparse
from pathlib import Path

import numpy as np

from benchmarks.common import median_time, pin_one_core
from realim.sim.actor import body_from_joints, mean_body
from realim.sim.bvh import load_motion, retarget_walk
from realim.sim.gait import GaitStyle, pose_walk
from realim.sim.gait_stats import GaitStats, gait_statistics, steady_walking
from realim.sim.walker import Walk

RATE_HZ = 30.0
METRICS = ("speed_mps", "step_frequency_hz", "hip_height_ratio", "pelvis_bob_m", "arm_swing_m")
RATIOS = ("shin_thigh_ratio", "forearm_upper_arm_ratio", "leg_height_ratio", "shoulder_hip_width_ratio")


def walk_from_speed(speed_mps: np.ndarray, turn_rad_s: float | np.ndarray = 0.0, crab_rad: float | np.ndarray = 0.0,
                    head_yaw_rad: float | np.ndarray = 0.0) -> Walk:  # fmt: skip
    """A walk integrated from per-frame speed and turn rate of the direction of travel, with a crab offset of
    the torso and a head yaw."""
    n = speed_mps.size
    heading = np.cumsum(np.broadcast_to(turn_rad_s, (n,))) / RATE_HZ
    xy = np.cumsum(speed_mps[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1), axis=0) / RATE_HZ
    return Walk(np.arange(n) / RATE_HZ, xy, heading + crab_rad, np.broadcast_to(head_yaw_rad, (n,)).copy(),
                np.zeros(n, np.uint8), RATE_HZ)  # fmt: skip


def benchmark_walk(duration_s: float = 240.0) -> Walk:
    """The 4-minute walk that is timed."""
    t = np.arange(round(duration_s * RATE_HZ)) / RATE_HZ
    speed = 1.1 + 0.4 * np.sin(2.0 * np.pi * t / 37.0)
    for start in (40.0, 110.0, 190.0):  # pauses of 3 s, with 1 s ramps
        speed *= np.clip(np.abs(t - start - 1.5) - 1.5, 0.0, 1.0)
    crab = np.deg2rad(75.0) * np.clip(np.minimum(t - 150.0, 170.0 - t), 0.0, 1.0)
    return walk_from_speed(speed, 0.35 * np.sin(2.0 * np.pi * t / 23.0), crab, 0.5 * np.sin(t / 3.0))


def capture_comparison(directory: Path) -> list[str]:
    """Markdown rows: metric | real capture (mean over takes) | Sim-IM gait."""
    pairs: list[tuple[GaitStats, GaitStats]] = []
    for path in sorted(directory.glob("dataset-2_walk_normal_*.bvh")):
        motion = load_motion(path)
        joints = motion.joints_zup_m[steady_walking(motion.joints_zup_m, motion.rate_hz)]
        real = gait_statistics(joints, motion.rate_hz)
        walk = walk_from_speed(np.full(round(20.0 * RATE_HZ), real.speed_mps))
        sim = pose_walk(walk, body_from_joints(joints), np.random.default_rng(0), style=GaitStyle())
        pairs.append((real, gait_statistics(sim.joints_map[60:-60], RATE_HZ)))
    rows = ["| metric | real capture | Sim-IM gait |", "|---|---|---|"]
    for name in METRICS:
        real_v, sim_v = (np.mean([getattr(p[k], name) for p in pairs]) for k in (0, 1))
        rows.append(f"| {name} | {real_v:.3f} | {sim_v:.3f} |")
    body = mean_body()
    walk = walk_from_speed(np.full(round(10.0 * RATE_HZ), 1.2))
    default = gait_statistics(pose_walk(walk, body, np.random.default_rng(0), style=GaitStyle()).joints_map,
                              RATE_HZ, height_m=body.height_m)  # fmt: skip
    for name in RATIOS:
        rows.append(f"| {name} | {np.mean([getattr(p[0], name) for p in pairs]):.3f} | {getattr(default, name):.3f} |")
    return rows


def main() -> None:
    """Print the posing time, and the capture comparison when asked."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--capture", type=Path, help="folder with the Bandai Namco dataset-2 walk_normal BVH files")
    args = parser.parse_args()
    pin_one_core()
    walk, body = benchmark_walk(), mean_body()
    pose_s, _ = median_time(lambda: pose_walk(walk, body, np.random.default_rng(0)), args.repeats)
    print(f"pose_walk, {walk.t_s.size} frames (4 min at 30 Hz): {pose_s:.3f} s (median of {args.repeats})")
    if args.capture is not None:
        clips = [load_motion(path) for path in sorted(args.capture.glob("dataset-2_walk_normal_*.bvh"))]
        retarget_s, _ = median_time(lambda: retarget_walk(walk, body, clips), args.repeats)
        print(f"retarget_walk, same walk, {len(clips)} takes: {retarget_s:.3f} s (median of {args.repeats})")
        print("\n".join(capture_comparison(args.capture)))


if __name__ == "__main__":
    main()

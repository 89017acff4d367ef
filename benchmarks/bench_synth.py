"""`realim synth` of one 4-minute sequence on one core (budget: at most 10 s), median of 3 runs; and
`realim synth raw` against real time and the ray-casting floor on 2 cores (issue 15).

Run: .venv/bin/python -m benchmarks.bench_synth [--repeats 3] [--minutes 4]
     .venv/bin/python -m benchmarks.bench_synth raw [--seconds 30] [--repeats 3] [--jobs 2]

The first times the library call the command makes (building, cloud, walk, gait, robot, writing), plus the whole
command in a subprocess (Python start-up and imports included).

`raw` runs `realim synth raw` of one recording (default rig jiang2024: rear 1280 x 720 and front 640 x 480
colour + depth at 30 / 15 Hz) as a command in a fresh process (its CPU time includes its rendering processes),
then, in this process and in the same run, renders frames of that recording's first sequence to say where a
frame's time goes, and casts the same building rays with open3d's RaycastingScene.cast_rays alone (all cores):
the library's floor, against which the simulator's own rays per second are set.
"""

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from benchmarks.common import median_time, pin_one_core, run_process
from realim.raw.rtabmap.codecs import encode_image
from realim.sim.depthpng import encode_depth_png
from realim.sim.frames import JPEG_QUALITY, FrameMaker
from realim.sim.recording import RawConfig
from realim.sim.schedule import CameraId, make_schedule
from realim.sim.sensors import Frame, body_capsules
from realim.sim.slam import simulate_slam
from realim.sim.synth import SynthConfig, simulated_sequences, synth_canonical


def canonical(args: argparse.Namespace) -> None:
    """Print the median time of synthesising one sequence, in-process and as a command."""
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


def _cpu_ms(fn: Callable[[], object], frames: int) -> float:
    """CPU time of this process (all its threads) per frame, ms."""
    t0 = time.process_time()
    fn()
    return (time.process_time() - t0) / frames * 1e3


def frame_costs(seconds: float, cam: CameraId, sample: int = 20) -> tuple[dict[str, float], float, int]:
    """Where a rendered frame's CPU time goes, and open3d's own ray-casting throughput on the same rays.

    Returns:
        CPU ms per frame by stage, open3d's rays per second (wall, all cores), rays per frame.
    """
    raw = RawConfig()
    config = SynthConfig(buildings=1, sequences_per_building=1, minutes=seconds / 60.0, seed=0)
    plan, building, body, truth = next(iter(simulated_sequences(config, rig=raw.rig)))
    schedule = make_schedule(truth.robot.t, raw.rig)
    seed = (*plan.seed, 0x4A57)
    maker = FrameMaker(truth, building, body, raw.rig, schedule, simulate_slam(truth.robot, schedule, raw.rig, seed),
                       raw.frame_options, seed)  # fmt: skip
    renderer, rays = maker.renderer(), maker.rays[cam]
    ks = np.linspace(0, schedule.camera_t[cam].size - 1, sample).astype(int)
    poses, people = [], []
    for k in ks:
        T_map_base, joints = maker._truth_at(float(schedule.camera_t[cam][k]))
        poses.append(T_map_base @ maker.T_base_optical[cam])
        people.append(body_capsules(joints, body))
    depth_max = maker.cameras[cam].depth_max_m

    def render(person: bool) -> list[Frame]:
        return [renderer.render(rays, T, c if person else None, np.random.default_rng(0), depth_max_m=depth_max)
                for T, c in zip(poses, people, strict=True)]  # fmt: skip

    frames = render(True)
    rgb, depth = [f.rgb for f in frames], [f.depth_mm for f in frames]
    import open3d as o3d

    cast_rays = []
    for T in poses:
        R, origin = T[:3, :3].astype(np.float32), T[:3, 3].astype(np.float32)
        d = rays.coarse.reshape(-1, 3)
        cast_rays.append(o3d.core.Tensor.from_numpy(np.hstack([np.broadcast_to(origin, d.shape), d @ R.T])))
    n = len(poses)
    costs = {
        "ray casting (open3d, all threads)": _cpu_ms(lambda: [renderer.scene.cast_rays(r) for r in cast_rays], n),
        "building frame (casting, colour, sensor depth)": _cpu_ms(lambda: render(False), n),
        "with the person": _cpu_ms(lambda: render(True), n),
        "JPEG": _cpu_ms(lambda: [encode_image(x, quality=JPEG_QUALITY) for x in rgb], n),
        "depth PNG": _cpu_ms(lambda: [encode_depth_png(x) for x in depth], n),
    }
    t0 = time.perf_counter()
    for r in cast_rays:
        renderer.scene.cast_rays(r)
    rays_per_s = sum(int(r.shape[0]) for r in cast_rays) / (time.perf_counter() - t0)
    return costs, rays_per_s, int(cast_rays[0].shape[0])


def raw_recording(args: argparse.Namespace) -> None:
    """Print `realim synth raw` against real time and the ray-casting floor, same run."""
    with tempfile.TemporaryDirectory() as tmp:
        runs = []
        for k in range(args.repeats):
            out = Path(tmp) / f"raw{k}"
            runs.append(run_process([sys.executable, "-m", "realim", "synth", "raw", str(out), "--minutes",
                                     str(args.seconds / 60.0), "--jobs", str(args.jobs), "--quiet"]))  # fmt: skip
            shutil.rmtree(out)
    wall_s, cpu_s = statistics.median(r.wall_s for r in runs), statistics.median(r.cpu_s for r in runs)
    rig = RawConfig().rig
    per_s = {CameraId.REAR: rig.rear.rate_hz, CameraId.FRONT: rig.front.rate_hz}
    print(f"synth raw of {args.seconds:g} s, rig {rig.name}, --jobs {args.jobs}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f} at the end, median of {args.repeats}:")  # fmt: skip
    print(f"  whole command  {wall_s:7.1f} s wall = {args.seconds / wall_s:.2f}x real time (budget >= 1x), "
          f"{cpu_s:.1f} CPU s = {cpu_s / args.seconds:.2f} CPU s per second recorded")  # fmt: skip
    needed, floor = 0.0, 0.0  # building rays per recorded second; open3d's seconds for them
    for cam in (CameraId.REAR, CameraId.FRONT):
        costs, rays_per_s, rays = frame_costs(args.seconds, cam)
        needed += rays * per_s[cam]
        floor += rays * per_s[cam] / rays_per_s
        print(f"  {cam.name.lower()} frame ({rays:,} building rays), CPU ms per frame, this process:")
        for stage, ms in costs.items():
            print(f"    {stage:48s} {ms:6.1f}")
        print(f"    open3d cast_rays alone: {rays_per_s / 1e6:.2f} M rays/s wall on all cores")
    print(
        f"  building rays per recorded second {needed / 1e6:.2f} M (rtabmap's 1 Hz keyframes, cast per pixel, "
        f"not counted): open3d alone needs {floor:.2f} s for them "
        f"(the floor: {1 / floor:.1f}x real time); the simulator cast them at "
        f"{needed * args.seconds / wall_s / 1e6:.2f} M rays/s = {floor * args.seconds / wall_s:.0%} of open3d's rate"
    )


def main() -> None:
    """Parse the arguments and run one of the two benchmarks."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", nargs="?", choices=["canonical", "raw"], default="canonical")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--minutes", type=float, default=4.0)
    parser.add_argument("--seconds", type=float, default=30.0, help="raw: length of the recording")
    parser.add_argument("--jobs", type=int, default=2, help="raw: rendering processes")
    args = parser.parse_args()
    if args.mode == "raw":
        raw_recording(args)
    else:
        canonical(args)


if __name__ == "__main__":
    main()

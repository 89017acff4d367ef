"""`realim view` on a 4-minute sequence with 1 M cloud points: time to the first frame, and what a step sends.

Run: .venv/bin/python -m benchmarks.bench_viewer [--repeats 3] [--points 1000000] [--steps 100]

Simulates one building with two 4-minute sequences (temporary folder), rebuilds the dataset with the test
sequence's cloud densified to `--points` points (each point jittered into copies inside its 5 cm voxel), and
predicts constant velocity for the test set. Then, on one core, medians of `--repeats` runs of the whole
command (`python -m realim view DATASET --sequence TEST -p cv.npz`, Python start-up included):

- start -> address printed (server listening), and start -> the first scene batch (cloud, map, skeleton,
  robot, forecasts) fully received by a websocket client: what a browser has to draw its first frame;
- a timeline step (a browser moving the frame slider by one): bytes sent to the browser and the time until
  the skeleton's update arrives, over `--steps` steps;
- the same first-frame figure without prediction files, and the static `.html` export's time and size;
- start -> the first screenshot of headless Chromium that shows the scene (cloud colours and the skeleton),
  polled over the DevTools protocol: an upper bound for a browser, as Chromium renders WebGL in software
  here (a GPU browser draws 1 M points in milliseconds).
"""

import argparse
import dataclasses
import os
import re
import select
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from viser import _messages

from benchmarks.common import median_time, pin_one_core
from realim.benchmark.prediction import write_prediction
from realim.benchmark.protocol import load_protocol
from realim.format.dataset import dataset_writer, open_dataset
from realim.format.sequence import PointCloud, Sequence, read_complete_sequence, read_sequence
from realim.models.baselines import predict_baseline
from realim.palette import PERSON_RGB
from realim.sim.synth import SynthConfig, synth_canonical
from realim.viewer.browser import Page, chromium, chromium_available
from realim.viewer.probe import Probe, gui_uuid

VOXEL_M = 0.05


def densified(seq: Sequence, points: int, seed: int = 0) -> Sequence:
    """The sequence with its cloud grown to `points` points, copies jittered inside each point's voxel."""
    rng = np.random.default_rng(seed)
    src = seq.cloud
    k = int(np.ceil(points / src.points_map.shape[0]))
    pts = np.repeat(src.points_map, k, axis=0)[:points]
    pts = pts + rng.uniform(-VOXEL_M / 2, VOXEL_M / 2, size=pts.shape).astype(np.float32)
    return dataclasses.replace(seq, cloud=PointCloud(points_map=pts, colors=np.repeat(src.colors, k, axis=0)[:points]))


def make_dataset(root: Path, points: int) -> tuple[Path, str, Path]:
    """(dataset, test sequence id, cv prediction file)."""
    raw = open_dataset(synth_canonical(root / "raw", SynthConfig(buildings=1, sequences_per_building=2,
                                                                   minutes=4.0), progress=False))  # fmt: skip
    split = raw.split("default")
    test = split.sets["test"][0]
    with dataset_writer(root / "sim", name=raw.name) as builder:
        for reader in raw.sequences():
            seq = read_complete_sequence(reader.path)
            builder.add(densified(seq, points) if reader.id == test else seq)
        builder.add_split(split)
    protocol = load_protocol("realim-v1")
    pred = root / "cv.npz"
    write_prediction(pred, predict_baseline("cv", open_dataset(root / "sim"), "default", "test", protocol))
    return root / "sim", test, pred


@dataclasses.dataclass
class Run:
    """One start of the command."""

    listening_s: float
    scene_s: float
    scene_bytes: int
    step_bytes: list[int]
    step_ms: list[float]


def start_and_probe(command: list[str], steps: int) -> Run:
    """Start `realim view`, time its first frame, step the timeline `steps` times, then Ctrl-C it."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stderr is not None
    try:
        select.select([proc.stdout], [], [], 120.0)
        line = proc.stdout.readline()
        listening = time.perf_counter() - t0
        match = re.search(r"(http://\S+/)", line)
        if match is None:
            msg = f"no address in {line!r}: {proc.stderr.read()}"
            raise RuntimeError(msg)
        probe = Probe.open(match[1])
        got = probe.receive_until(lambda m: m.get("name") == "/map/cloud" and "props" in m, timeout_s=60.0)
        scene = time.perf_counter() - t0
        scene_bytes = sum(f.nbytes for f in got)
        probe.receive()
        probe.announce_camera()
        probe.receive()
        slider = gui_uuid(probe.messages, "Frame")
        step_bytes, step_ms = [], []
        for k in range(1, steps + 1):
            s0 = time.perf_counter()
            probe.send(_messages.GuiUpdateMessage(slider, {"value": 1000 + k}))
            first = probe.receive_until(lambda m: m.get("name") == "/map/person/bones", timeout_s=10.0)
            step_ms.append((time.perf_counter() - s0) * 1000.0)
            rest = probe.receive(quiet_s=0.15)
            step_bytes.append(sum(f.nbytes for f in first + rest))
        probe.close()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    return Run(listening, scene, scene_bytes, step_bytes, step_ms)


def browser_first_frame(command: list[str], png: Path, colors: np.ndarray) -> float:
    """Seconds from starting `realim view` to a Chromium screenshot that shows cloud colours and the skeleton."""
    colors = colors.astype(np.int16)
    tinted = np.unique(colors[np.ptp(colors, axis=1) >= 12], axis=0)

    def shows_scene(path: Path) -> bool:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        assert image is not None, path
        view = image[::2, : 1280 - 350 : 2, ::-1].reshape(-1, 3).astype(np.int16)
        person = (np.abs(view - np.array(PERSON_RGB)).max(axis=-1) <= 40).sum() >= 5
        cloud = np.zeros(len(view), dtype=bool)
        for rgb in tinted:
            cloud |= np.abs(view - rgb).max(axis=-1) <= 6
        return bool(person) and cloud.mean() > 0.02

    pinned = os.sched_getaffinity(0)
    os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))  # the browser gets every core; realim view one
    try:
        with chromium() as page:
            os.sched_setaffinity(0, pinned)
            return _time_first_frame(page, command, png, shows_scene)
    finally:
        os.sched_setaffinity(0, pinned)


def _time_first_frame(page: Page, command: list[str], png: Path, shows_scene: Callable[[Path], bool]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    try:
        select.select([proc.stdout], [], [], 120.0)
        url = re.search(r"(http://\S+/)", proc.stdout.readline())[1]  # type: ignore[index]
        page.open(url)
        page.wait_for(png, shows_scene, timeout_s=120.0, every_s=0.05)
        return time.perf_counter() - t0
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)


def main() -> None:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    core = pin_one_core()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        dataset, test, pred = make_dataset(root, args.points)
        n_frames = read_sequence(dataset / test).human.t.size
        base = [sys.executable, "-m", "realim", "view", "--port", "0"]
        with_pred = [*base, str(dataset), "--sequence", test, "-p", str(pred)]
        runs = [start_and_probe(with_pred, args.steps if r == 0 else 0) for r in range(args.repeats)]
        plain = [start_and_probe([*base, str(dataset / test)], 0) for _ in range(args.repeats)]
        out = root / "scene.html"

        def export() -> int:
            out.unlink(missing_ok=True)
            subprocess.run([*base, str(dataset), "--sequence", test, "-p", str(pred), "--export", str(out)],
                           check=True, capture_output=True)  # fmt: skip
            return out.stat().st_size

        export_s, export_bytes = median_time(export, 1)
        colors = read_complete_sequence(dataset / test).cloud.colors
        browser_s = browser_first_frame(with_pred, root / "first.png", colors) if chromium_available() else None
    med = statistics.median
    steps = runs[0]
    print(f"one core (cpu {core}); {test}: 4 min, {n_frames} frames, {args.points:,} cloud points; "
          f"median of {args.repeats} starts")  # fmt: skip
    print(f"  start -> address printed (listening)         {med(r.listening_s for r in runs):6.2f} s")
    print(f"  start -> first scene batch received, with cv  {med(r.scene_s for r in runs):6.2f} s   (budget 3 s)")
    print(f"  start -> first scene batch, no predictions    {med(r.scene_s for r in plain):6.2f} s")
    print(f"  first scene batch size                        {med(r.scene_bytes for r in runs) / 2**20:6.1f} MiB")
    print(
        f"  timeline step ({len(steps.step_bytes)} steps): median {med(steps.step_bytes):.0f} B, "
        f"max {max(steps.step_bytes)} B sent; skeleton update after {med(steps.step_ms):.1f} ms median"
    )
    print(f"  static export (.html, whole command)          {export_s:6.2f} s, {export_bytes / 2**20:.1f} MiB")
    if browser_s is not None:
        print(f"  start -> headless Chromium shows the scene    {browser_s:6.2f} s   (software WebGL, one run)")


if __name__ == "__main__":
    main()

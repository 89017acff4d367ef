"""The README's main job, end to end on the embedded default.

Simulate the default dataset, validate and summarise it, forecast its test set with the baselines and the
shipped reference model and score them, simulate one raw robot recording, convert it and check it against its
truth, host the benchmark server on it and submit to it over HTTP, then name (or run) the viewer command that
shows it all.
"""

import importlib.util
import json
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

from realim.benchmark.prediction import Prediction, make_metadata, write_prediction
from realim.benchmark.protocol import Protocol, load_protocol
from realim.benchmark.score import format_table, score_file
from realim.errors import FormatError
from realim.format.dataset import DatasetReader, open_dataset
from realim.format.info import format_summaries, summarize
from realim.format.validate import validate_path
from realim.io import read_npz, save_json
from realim.leaderboard.admin import add_team, add_token
from realim.leaderboard.config import site_config
from realim.leaderboard.models import Scope
from realim.leaderboard.seed import seed_site
from realim.leaderboard.site import init_site, open_site
from realim.models.baselines import constant_velocity, predict_baseline
from realim.sim.recording import RawConfig
from realim.sim.synth import SynthConfig, synth_canonical

__all__ = ["DEMO_CONFIG", "STEPS", "DemoConfig", "Echo", "run_demo", "view_command"]

Echo = Callable[[str], None]


@dataclass(frozen=True)
class DemoConfig:
    """What the demo makes.

    Attributes:
        dataset: the canonical dataset (the default is the one the shipped weights were trained on).
        raw: the raw recording that is converted and checked against its truth.
        recorder: how that recording is made (rig, containers, faults, detector noise, rendering processes).
        baselines: numpy baselines scored beside the reference model.
        reference: also forecast with the shipped PathNet+GRU weights (needs torch, the `models` extra).
    """

    dataset: SynthConfig = field(default_factory=SynthConfig)
    # 20 s: the raw simulator renders about 0.5x real time on 2 cores, and the demo is meant to end within 2 minutes
    raw: SynthConfig = field(default_factory=lambda: SynthConfig(buildings=1, sequences_per_building=1, minutes=1 / 3))
    recorder: RawConfig = field(default_factory=lambda: RawConfig(workers=2))  # two processes render: 2 cores
    baselines: tuple[str, ...] = ("cv", "kalman")
    reference: bool = True


DEMO_CONFIG = DemoConfig()
STEPS = 7


def run_demo(out: Path, *, config: DemoConfig | None = None, echo: Echo = print) -> list[Path]:
    """Run every step of the demo into `out`, reusing what an earlier run left there.

    Returns:
        The prediction files written (or reused), for the viewer.

    Raises:
        FormatError: a dataset left at `out` by something else is invalid (it is never overwritten).
    """
    config = config or DEMO_CONFIG
    dataset = out / "sim-im"
    _simulate(dataset, config.dataset, echo)
    echo(f"[2/{STEPS}] validating {dataset}")
    _check_valid(dataset)
    echo("  valid: schemas, checksums and arrays of every sequence")
    echo(f"[3/{STEPS}] summary of {dataset}")
    echo(format_summaries(summarize(dataset)))
    protocol, ds = load_protocol("realim-v1"), open_dataset(dataset)
    echo(f"[4/{STEPS}] baselines and the reference model on the default split's test set, protocol {protocol.name}")
    files = [_scored(out, method, ds, protocol, echo) for method in _methods(config, echo)]
    echo(f"[5/{STEPS}] a raw robot recording (ROS bag + rtabmap database), converted and checked against truth")
    _raw_roundtrip(out / "raw-check", config, echo)
    _benchmark_server(out, dataset, config, echo)
    return files


def view_command(out: Path, files: list[Path]) -> str:
    """The one command that opens the demo's dataset and forecasts in the browser."""
    return " ".join(["realim view", str(out / "sim-im"), *(f"-p {f}" for f in files)])


def _simulate(dataset: Path, config: SynthConfig, echo: Echo) -> None:
    if dataset.exists():
        _check_valid(dataset, hint="remove it or pass another --out")
        echo(f"[1/{STEPS}] reusing the simulated dataset at {dataset}")
        return
    echo(f"[1/{STEPS}] simulating {config.buildings} buildings x {config.sequences_per_building} sequences "
         f"x {config.minutes:g} min into {dataset}")  # fmt: skip
    synth_canonical(dataset, config)


def _check_valid(dataset: Path, hint: str = "") -> None:
    problems = validate_path(dataset)
    if problems:
        msg = f"{dataset}: exists but is not a valid dataset ({problems[0]}){'; ' + hint if hint else ''}"
        raise FormatError(msg)


def _methods(config: DemoConfig, echo: Echo) -> list[str]:
    methods = list(config.baselines)
    if not config.reference:
        return methods
    if importlib.util.find_spec("torch") is None:  # only realim.models imports torch
        echo("  reference model skipped: torch is not installed (pip install 'realim[models]')")
        return methods
    return [*methods, "pathnet-gru"]


def _scored(out: Path, method: str, ds: DatasetReader, protocol: Protocol, echo: Echo) -> Path:
    path, json_path = out / f"{method}.npz", out / f"{method}-score.json"
    if not path.exists():
        write_prediction(path, _predict(method, ds, protocol))
    result = score_file(path, ds, "default", "test", protocol)
    if not json_path.exists():
        save_json(json_path, result)
    echo(format_table(result))
    echo(f"  predictions {path}, scores {json_path}")
    return path


def _predict(method: str, ds: DatasetReader, protocol: Protocol) -> Prediction:
    if method != "pathnet-gru":
        return predict_baseline(method, ds, "default", "test", protocol)
    from realim.models.checkpoint import reference_checkpoint
    from realim.models.predictor import predict_checkpoint

    return predict_checkpoint(reference_checkpoint(), ds, "default", "test", protocol)


def _raw_roundtrip(work: Path, config: DemoConfig, echo: Echo) -> None:
    from realim.roundtrip import raw_roundtrip

    for name, accuracy in raw_roundtrip(work, config.raw, config.recorder, progress=True).items():
        a = accuracy.as_dict()
        echo(f"  {name}: joints MPJPE {a['mpjpe_mm']:.1f} mm, root path {a['root_path_mm']:.1f} mm, robot position "
             f"max {a['robot_position_max_mm']:.1f} mm, heading max {a['robot_heading_max_deg']:.2f} deg, occupied map "
             f"cells within one cell {a['map_occupied_agreement']:.1%}")  # fmt: skip
        echo(f"  recording {work / 'raw' / name}, converted sequence {work / 'converted' / name}")


def _benchmark_server(out: Path, dataset: Path, config: DemoConfig, echo: Echo) -> None:
    """Host the benchmark on the demo dataset: a site with the hosted baselines and the reference model, the
    server on a free local port, and one participant's file (forecast from the served inputs alone) submitted
    through the real HTTP API with `realim submit --wait`."""
    site_dir = out / "site"
    echo(f"[6/{STEPS}] the benchmark server: site {site_dir}, hosted baselines, one submission over HTTP")
    if site_dir.exists():
        site = open_site(site_dir)
        echo(f"  reusing the site at {site_dir}")
    else:
        site = init_site(site_dir, site_config(dataset, title="Real-IM benchmark (demo)"))
    seed_site(site, reference=config.reference, echo=echo)
    db = site.database()
    try:
        team = f"demo participant {len(list(site.store_dir.glob('??/*.npz')))}"  # a new team on every run
        add_team(db, team)
        token = add_token(db, site.secret, team, Scope.PARTICIPANT, label="realim demo")
    finally:
        db.dispose()
    cmd = [sys.executable, "-m", "realim", "leaderboard", "serve", str(site_dir), "--port", "0", "--workers", "1"]
    server = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        first = server.stdout.readline() if server.stdout else ""
        url = first.split(" at ", 1)[1].split("/ with", 1)[0] if " at http://" in first else ""
        if not url:
            msg = f"the benchmark server did not start: {first.strip() or 'no output'}"
            raise FormatError(msg)
        echo(f"  serving at {url}/ (server and one scoring worker)")
        inputs = out / "site-test-inputs.npz"
        with httpx.Client(base_url=url, timeout=120) as client:
            inputs.write_bytes(client.get("/api/v1/phases/test/inputs").raise_for_status().content)
        pred = _participant(inputs, out / f"participant-{team.rsplit(' ', 1)[1]}.npz")
        echo(f"  a participant forecast the served inputs ({inputs}) into {pred}; realim submit --wait:")
        env = os.environ | {"REALIM_TOKEN": token}  # never on a command line
        submit = [sys.executable, "-m", "realim", "submit", str(pred), "--server", url, "--phase", "test", "--wait",
                  "--quiet"]  # fmt: skip
        done = subprocess.run(submit, env=env, capture_output=True, text=True, check=False)
        echo(done.stdout.rstrip())
        if done.returncode != 0:
            msg = f"realim submit failed ({done.returncode}): {done.stderr.strip().splitlines()[-1:]}"
            raise FormatError(msg)
    finally:
        server.terminate()
        server.wait(timeout=30)
        if server.stdout is not None:
            server.stdout.close()
    echo(f"  server stopped; to look at the boards in a browser: realim leaderboard serve {site_dir} --port 8000 "
         "(then open http://127.0.0.1:8000/)")  # fmt: skip


def _participant(inputs: Path, out: Path) -> Path:
    """A participant's constant-velocity forecast of the served inputs alone (no access to any future)."""
    if out.exists():
        return out
    arrays = read_npz(inputs)
    meta = json.loads(str(arrays["metadata"]))
    protocol = load_protocol(meta["protocol"])
    joints = constant_velocity(arrays["history_map"], protocol.future)
    metadata = make_metadata(protocol=protocol, split=meta["split"], set_name=meta["set"], dataset=meta["dataset"],
                             method="cv participant",
                             description="constant velocity from the served inputs")  # fmt: skip
    write_prediction(out, Prediction(window_ids=np.asarray(arrays["window_id"]), joints=joints, samples=None,
                                     prob=None, metadata=metadata))  # fmt: skip
    return out

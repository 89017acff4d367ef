"""`realim view` as users run it: bad inputs, a real server process stopped with Ctrl-C, static exports."""

import re
import select
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from realim.cli import cli
from realim.format.dataset import open_dataset
from realim.format.sequence import SequenceReader
from realim.viewer.probe import Probe, decode_recording, nodes_added
from realim.viewer.scene import bone_segments


def run(*args: object) -> Result:
    return CliRunner().invoke(cli, ["view", *(str(a) for a in args)])


def one_line_error(result: Result, text: str) -> None:
    assert result.exit_code == 2, result.output
    assert result.stderr.count("\n") == 1 and text in result.stderr and "Traceback" not in result.output


def test_bad_inputs_get_one_line_and_exit_2_before_any_server(
    sim_dataset: Path, other_dataset: Path, baseline_files: dict[str, Path], tmp_path: Path
) -> None:
    one_line_error(run(tmp_path / "missing"), "missing: does not exist; pass a sequence or dataset folder")
    one_line_error(run(tmp_path), "is neither a sequence (sequence.json) nor a dataset (dataset.json)")
    one_line_error(run(sim_dataset, "--sequence", "zz_f9_seq9"), "no sequence 'zz_f9_seq9'")
    one_line_error(run(other_dataset, "-p", baseline_files["cv"]), "window ids are")  # made for sim_dataset
    one_line_error(run(sim_dataset, "-p", tmp_path / "none.npz"), "none.npz: prediction file is missing")
    one_line_error(run(sim_dataset, "-p", baseline_files["cv"], "--set", "train"), "metadata.set is 'test'")
    lone = tmp_path / "lone"
    lone.mkdir()
    seq = SequenceReader(sim_dataset / open_dataset(sim_dataset).sequence_ids[0]).path
    for name in ("sequence.json", "human.npz", "robot.npz", "map.yaml", "map.pgm", "cloud.ply"):
        (lone / name).write_bytes((seq / name).read_bytes())
    one_line_error(run(lone, "-p", baseline_files["cv"]), "prediction files need the dataset")
    one_line_error(run(sim_dataset, "--export", tmp_path / "scene.png"), "export to a .html file")
    taken = tmp_path / "taken.html"
    taken.write_text("keep me")
    one_line_error(run(sim_dataset, "--export", taken), "exists already")
    assert taken.read_text() == "keep me" and sorted(p.name for p in tmp_path.iterdir()) == ["lone", "taken.html"]


def test_the_command_prints_its_address_serves_the_scene_and_stops_on_ctrl_c(sim_dataset: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "realim", "view", str(sim_dataset), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None  # stdout=PIPE
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60.0)
        assert ready, "realim view printed nothing within 60 s"
        line = proc.stdout.readline()
        match = re.search(r"at (http://127\.0\.0\.1:(\d+)/) · Ctrl-C stops", line)
        assert match, line
        with Probe.open(match[1]) as probe:
            probe.receive()
            assert {"/map/cloud", "/map/occupancy", "/map/person/bones"} <= set(nodes_added(probe.messages))
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert out.strip().endswith("realim view: stopped") and "Traceback" not in err
    with pytest.raises(OSError):  # nothing listens there any more
        Probe.open(match[1], timeout_s=2.0)


@pytest.mark.parametrize("suffix", [".html", ".viser"])
def test_static_exports_hold_the_scene_and_its_timeline(
    sim_dataset: Path, baseline_files: dict[str, Path], tmp_path: Path, suffix: str
) -> None:
    test_seq = open_dataset(sim_dataset).split("default").sets["test"][0]
    out = tmp_path / f"scene{suffix}"
    result = run(sim_dataset, "--sequence", test_seq, "-p", baseline_files["cv"], "--export", out)
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.output and out.is_file()
    data = out.read_bytes()
    if suffix == ".html":
        assert data.startswith(b"<!") and b"__VISER_EMBED_DATA__" in data
    recording = decode_recording(data)
    human = SequenceReader(sim_dataset / test_seq).human
    assert recording.duration_s == pytest.approx(human.t[-1] - human.t[0], abs=0.2)
    created = nodes_added([m for _, m in recording.messages])
    assert {"/map/cloud", "/map/occupancy", "/map/person/bones", "/map/forecast/prediction_0"} <= set(created)
    bones = [
        (t, np.asarray(m["updates"]["points"]).reshape(-1, 2, 3))
        for t, m in recording.messages
        if m["type"] == "SceneNodeUpdateMessage" and m["name"] == "/map/person/bones"
    ]
    assert len(bones) > 100
    t, points = bones[len(bones) // 2]
    frame = int(np.argmin(np.abs(human.t - (human.t[0] + t))))
    np.testing.assert_allclose(points, bone_segments(human.joints_map[frame]), atol=0.05)
    forecasts = [
        t
        for t, m in recording.messages
        if m["type"] == "SceneNodeUpdateMessage" and m["name"] == "/map/forecast/prediction_0"
    ]
    assert len(forecasts) > 10 and forecasts == sorted(forecasts)


def test_an_interrupted_export_leaves_nothing(
    sim_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from realim.viewer.nodes import SequenceNodes  # the class the export drives

    def interrupt(*_: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(SequenceNodes, "show_frame", interrupt)
    result = run(sim_dataset, "--export", tmp_path / "cut.html")
    assert result.exit_code == 130 and list(tmp_path.iterdir()) == []


def test_the_cli_imports_viser_only_for_view_and_the_viewer_never_imports_torch() -> None:
    code = (
        "import sys; import realim.cli; assert 'viser' not in sys.modules, 'viser at CLI start-up'; "
        "import realim.viewer.app, realim.viewer.export; assert 'torch' not in sys.modules, 'torch in the viewer'"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr

"""The live viewer seen through a real websocket client: what arrives, what a step sends, what the panel does."""

import json
import shutil
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from viser import _messages

from realim.format.dataset import open_dataset
from realim.format.sequence import SequenceReader
from realim.format.skeleton import ROOT
from realim.palette import height_colors
from realim.typing import NDArrayFloat
from realim.viewer.app import ViewerApp, ViewerConfig, open_viewer
from realim.viewer.nodes import skeleton_frames
from realim.viewer.probe import Frame, Probe, gui_uuid, node_updates, nodes_added
from realim.viewer.scene import bone_segments, fill_missing, forecast_segments, ground_texture

Opener = Callable[..., ViewerApp]


@pytest.fixture
def open_app(free_port: Callable[[], int]) -> Iterator[Opener]:
    """Open viewers on free ports; every one is stopped afterwards."""
    apps: list[ViewerApp] = []

    def opener(path: Path, **kwargs: Any) -> ViewerApp:
        app = open_viewer(ViewerConfig(path=path, port=kwargs.pop("port", free_port()), **kwargs))
        apps.append(app)
        return app

    yield opener
    for app in apps:
        app.stop()


def points(message_props: dict[str, Any], key: str = "points") -> NDArrayFloat:
    return np.asarray(message_props[key]).reshape(-1, 2, 3) if key == "points" else np.asarray(message_props[key])


def set_gui(probe: Probe, label: str, value: Any, *, until: str | None = None) -> list[Frame]:
    """Change a panel element the way a browser does, and collect what the server sends back (at least up to
    the creation of the node named `until`)."""
    probe.send(_messages.GuiUpdateMessage(gui_uuid(probe.messages, label), {"value": value}))
    first = [] if until is None else probe.receive_until(lambda m: m.get("name") == until and "props" in m)
    return first + probe.receive()


def connected(app: ViewerApp) -> Probe:
    probe = Probe.open(app.url)
    probe.receive()
    probe.announce_camera()
    probe.receive()
    return probe


def test_the_scene_arrives_with_cloud_map_skeleton_robot_and_forecasts(
    open_app: Opener, sim_dataset: Path, test_sequence: str, baseline_files: dict[str, Path]
) -> None:
    app = open_app(sim_dataset, sequence=test_sequence, predictions=(baseline_files["cv"], baseline_files["zero"]))
    reader = SequenceReader(sim_dataset / test_sequence)
    with Probe.open(app.url) as probe:
        probe.receive()
        nodes = nodes_added(probe.messages)
    for name in (
        "/map/cloud",
        "/map/occupancy",
        "/map/person/bones",
        "/map/person/joints",
        "/map/robot_path",
        "/map/robot/rear_camera",
        "/map/robot/front_camera",
        "/map/forecast/history",
        "/map/forecast/truth",
        "/map/forecast/prediction_0",
        "/map/forecast/prediction_1",
    ):
        assert name in nodes, name
    origin = app.view.origin
    root_position = [m for m in probe.messages if m["type"] == "SetPositionMessage" and m["name"] == "/map"]
    np.testing.assert_allclose(root_position[-1]["position"], -origin)
    assert abs(origin[0]) > 1.0  # the cloud's centroid is far from the map origin: recentring matters
    cloud = nodes["/map/cloud"]["props"]
    assert cloud["precision"] == "float32" and cloud["points"].dtype == np.float32
    np.testing.assert_array_equal(cloud["points"].reshape(-1, 3), reader.cloud.points_map)
    np.testing.assert_array_equal(cloud["colors"].reshape(-1, 3), reader.cloud.colors)
    png = nodes["/map/occupancy"]["props"]
    image = cv2.imdecode(np.frombuffer(png["_data"], dtype=np.uint8), cv2.IMREAD_COLOR)
    assert image is not None, "the occupancy texture is not a decodable PNG"
    np.testing.assert_array_equal(image[..., ::-1], ground_texture(reader.grid).image)
    np.testing.assert_array_equal(
        points(nodes["/map/person/bones"]["props"]), bone_segments(reader.human.joints_map[0])
    )
    # the first window of the sequence is drawn: history, truth and both forecasts
    fc = app.forecasts
    assert fc is not None and app.window == int(fc.windows_of(test_sequence)[0])
    w = app.window
    present = fc.history[w, -1, ROOT]
    frames = skeleton_frames(fc.protocol.future, fc.protocol.rate_hz)
    for k, f in enumerate(fc.files):
        drawn = node_updates(probe.messages, f"/map/forecast/prediction_{k}")
        latest = points(drawn[-1]) if drawn else points(nodes[f"/map/forecast/prediction_{k}"]["props"])
        np.testing.assert_array_equal(latest, forecast_segments(present, f.joints[w], frames))


def test_a_timeline_step_moves_the_skeleton_as_the_truth_says_and_sends_only_that(
    open_app: Opener, sim_dataset: Path, test_sequence: str
) -> None:
    app = open_app(sim_dataset, sequence=test_sequence)
    joints = SequenceReader(sim_dataset / test_sequence).human.joints_map
    with connected(app) as probe:
        frames = set_gui(probe, "Frame", 45)
    messages = [m for f in frames for m in f.messages]
    bones = node_updates(messages, "/map/person/bones")
    assert len(bones) == 1
    np.testing.assert_array_equal(points(bones[0]), bone_segments(joints[45]))
    assert not np.allclose(points(bones[0]), bone_segments(joints[0]), atol=1e-3)  # the person walked
    np.testing.assert_array_equal(
        np.asarray(node_updates(messages, "/map/person/joints")[0]["points"]).reshape(-1, 3), fill_missing(joints[45])
    )
    # the browser's camera follows the person: it now looks at the root of frame 45
    look = [m["look_at"] for m in messages if m["type"] == "SetCameraLookAtMessage"]
    np.testing.assert_allclose(look[-1], joints[45, ROOT] - app.view.origin, atol=1e-5)
    # nothing big: no node is re-created, and the whole step is a few hundred bytes a message
    assert not [m for m in messages if "props" in m and m["type"] != "GuiUpdateMessage"]
    assert sum(f.nbytes for f in frames) < 4096
    assert app.panel.time.value == app.view.timeline.readout(45)


def test_picking_a_window_draws_its_forecast_and_moves_the_timeline(
    open_app: Opener, sim_dataset: Path, test_sequence: str, baseline_files: dict[str, Path]
) -> None:
    app = open_app(sim_dataset, sequence=test_sequence, predictions=(baseline_files["cv"],))
    fc = app.forecasts
    assert fc is not None
    with connected(app) as probe:
        set_gui(probe, "Sort by", "worst path mean3s: cv")
        worst = int(
            np.nanargmax(
                np.where(fc.seq_of_window == fc.sequence_ids.index(test_sequence), fc.files[0].path_mm[:, -1], -np.inf)
            )
        )
        assert app.window == int(fc.windows_of(test_sequence)[0])  # re-sorting keeps the window shown
        options = [m for m in probe.messages if m["type"] == "GuiUpdateMessage" and "options" in m["updates"]]
        first = options[-1]["updates"]["options"][0]
        assert first.startswith(f"{fc.window_ids[worst]} @") and first.endswith(
            f"{fc.files[0].path_mm[worst, -1]:.0f} mm"
        )
        frames = set_gui(probe, "Window", first)
    messages = [m for f in frames for m in f.messages]
    assert app.window == worst
    drawn = node_updates(messages, "/map/forecast/prediction_0")
    frames_drawn = skeleton_frames(fc.protocol.future, fc.protocol.rate_hz)
    expected = forecast_segments(fc.history[worst, -1, ROOT], fc.files[0].joints[worst], frames_drawn)
    np.testing.assert_array_equal(points(drawn[-1]), expected)
    present_frame = app.view.timeline.frame_at(float(fc.present_s[worst]))
    assert app.panel.frame.value == present_frame
    np.testing.assert_allclose(app.view.joints_map[present_frame, ROOT], fc.history[worst, -1, ROOT], atol=0.02)
    assert app.panel.windows is not None  # prediction files give the panel its windows section
    assert f"{fc.files[0].path_mm[worst, 0]:.0f}" in app.panel.windows.errors.content


def test_layers_colour_modes_and_the_sequence_picker(open_app: Opener, sim_dataset: Path) -> None:
    app = open_app(sim_dataset)
    ids = list(app.inputs.source.sequences)
    with connected(app) as probe:
        hidden = [m for f in set_gui(probe, "point cloud", False) for m in f.messages]
        assert {"type": "SetSceneNodeVisibilityMessage", "name": "/map/cloud", "visible": False}.items() <= {
            **next(m for m in hidden if m["type"] == "SetSceneNodeVisibilityMessage")
        }.items()
        recoloured = [m for f in set_gui(probe, "Colour by", "height") for m in f.messages]
        colors = np.asarray(node_updates(recoloured, "/map/cloud")[0]["colors"]).reshape(-1, 3)
        np.testing.assert_array_equal(colors, height_colors(app.view.cloud.points_map[:, 2]))
        switched = [m for f in set_gui(probe, "Sequence", ids[1], until="/map/cloud") for m in f.messages]
    assert app.view.id == ids[1]
    new_cloud = nodes_added(switched)["/map/cloud"]["props"]
    np.testing.assert_array_equal(
        new_cloud["points"].reshape(-1, 3), SequenceReader(sim_dataset / ids[1]).cloud.points_map
    )
    hidden_again = [m for m in switched if m["type"] == "SetSceneNodeVisibilityMessage" and m["name"] == "/map/cloud"]
    assert hidden_again[-1]["visible"] is False  # the panel's settings carry over to the new sequence


def click(probe: Probe, label: str, value: Any = True) -> None:
    """Press a button (or one of a button group's), as a browser does."""
    probe.send(_messages.GuiUpdateMessage(gui_uuid(probe.messages, label), {"value": value}))


def test_play_and_step_buttons_move_the_timeline(open_app: Opener, sim_dataset: Path) -> None:
    app = open_app(sim_dataset)
    timeline = app.view.timeline
    with connected(app) as probe:
        click(probe, "Play")
        deadline = time.monotonic() + 10.0
        while app.panel.frame.value == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        click(probe, "Play")  # the same button, now labelled Pause
        probe.receive()
        stopped_at = app.panel.frame.value
        assert stopped_at > 0 and app.panel.play.label == "Play"
        probe.receive(quiet_s=0.3)
        assert app.panel.frame.value == stopped_at  # paused
        for step in ("+1 s", "+1 s", "-1"):
            click(probe, "Step", step)
            probe.receive()
    assert app.panel.frame.value == timeline.step_seconds(timeline.step_seconds(stopped_at, 1.0), 1.0) - 1


def test_frustums_sit_where_the_manifest_mounts_the_cameras(
    open_app: Opener, sim_dataset: Path, tmp_path: Path
) -> None:
    source = sim_dataset / open_dataset(sim_dataset).sequence_ids[0]
    with connected(open_app(source)) as probe:
        nodes = nodes_added(probe.messages)
    rear = SequenceReader(source).meta.cameras["rear"]
    assert "/map/robot/rear_camera" in nodes and "/map/robot/front_camera" in nodes
    placed = [m for m in probe.messages if m["type"] == "SetPositionMessage" and m["name"] == "/map/robot/rear_camera"]
    np.testing.assert_allclose(placed[-1]["position"], rear.T_base_optical[:3, 3], atol=1e-6)
    # a sequence that does not record its cameras gets no frustums, and the panel says why
    seq = tmp_path / "no-cameras"
    shutil.copytree(source, seq)
    manifest = json.loads((seq / "sequence.json").read_text())
    del manifest["cameras"]
    (seq / "sequence.json").write_text(json.dumps(manifest))
    with connected(open_app(seq)) as probe:
        nodes = nodes_added(probe.messages)
        markdown = " ".join(
            str(m["props"].get("_markdown", "")) for m in probe.messages if m["type"] == "GuiMarkdownMessage"
        )
    assert "/map/robot" in nodes and not any(name.endswith("_camera") for name in nodes)
    assert "no camera calibration recorded" in markdown


def test_keyframes_of_both_cameras_show_in_the_panel(open_app: Opener, sim_dataset: Path, tmp_path: Path) -> None:
    seq = tmp_path / "with-keyframes"
    shutil.copytree(sim_dataset / open_dataset(sim_dataset).sequence_ids[0], seq)
    t0 = float(SequenceReader(seq).human.t[0])
    (seq / "keyframes").mkdir()
    for stamp, camera, bgr in (
        (t0, "rear", (0, 0, 255)),
        (t0 + 10.0, "rear", (255, 0, 0)),
        (t0 + 1.0, "front", (0, 255, 0)),
    ):
        assert cv2.imwrite(str(seq / "keyframes" / f"{stamp:.3f}_{camera}.jpg"), np.full((60, 80, 3), bgr, np.uint8))
    app = open_app(seq)
    assert app.inputs.source.dataset is None  # a sequence folder on its own
    with connected(app) as probe:
        first = probe.messages
        frames = set_gui(probe, "Frame", app.view.timeline.frame_at(t0 + 9.0))
    labels = {m["props"]["label"] for m in first if m["type"] == "GuiImageMessage"}
    assert labels == {"rear camera · keyframe at 0.00 s", "front camera · keyframe at 1.00 s"}
    images = [
        m["updates"]["_data"]
        for f in frames
        for m in f.messages
        if m["type"] == "GuiUpdateMessage" and "_data" in m["updates"]
    ]
    assert len(images) == 1  # only the rear camera's nearest keyframe changed
    decoded = cv2.imdecode(np.frombuffer(images[0], dtype=np.uint8), cv2.IMREAD_COLOR)
    assert decoded is not None, "the keyframe update is not a decodable image"
    rgb = decoded[..., ::-1]
    assert rgb.shape == (60, 80, 3) and rgb[..., 2].mean() > 200 and rgb[..., 0].mean() < 40  # the blue one


def test_a_busy_port_moves_to_the_next_and_stop_frees_it(open_app: Opener, sim_dataset: Path) -> None:
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        busy = blocker.getsockname()[1]
        app = open_app(sim_dataset, port=busy)
        bound = app.server.get_port()
        assert bound != busy and app.url == f"http://127.0.0.1:{bound}/"
        with Probe.open(app.url) as probe:
            assert probe.receive()
    app.stop()
    again = open_app(sim_dataset, port=bound)  # a server stopped leaves its port to the next one
    assert again.server.get_port() == bound

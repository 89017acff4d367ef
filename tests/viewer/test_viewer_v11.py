"""The viewer on format v1.1 data: sequences without a robot or a cloud, and environments shared per building."""

from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from realim.format import environment as env_module
from realim.format.cloud import read_cloud
from realim.format.environment import ENVIRONMENTS
from realim.format.sequence import SequenceReader
from realim.viewer.app import ViewerApp, ViewerConfig, open_viewer
from realim.viewer.panel import info_markdown
from realim.viewer.probe import Probe, nodes_added
from realim.viewer.scene import bone_segments
from realim.viewer.source import load_view


@pytest.fixture
def app_of(free_port: Callable[[], int]) -> Iterator[Callable[[Path], ViewerApp]]:
    apps: list[ViewerApp] = []

    def opener(path: Path) -> ViewerApp:
        apps.append(open_viewer(ViewerConfig(path=path, port=free_port())))
        return apps[-1]

    yield opener
    for app in apps:
        app.stop()


def test_a_sequence_without_robot_or_cloud_shows_its_person_and_map(
    bare_dataset: Path, app_of: Callable[[Path], ViewerApp]
) -> None:
    view = load_view(bare_dataset / "ha_f1_seq1")
    human = SequenceReader(bare_dataset / "ha_f1_seq1").human
    assert not view.has_robot and view.robot_xyz_map.shape == (0, 3) and view.cloud.points_map.shape == (0, 3)
    np.testing.assert_allclose(view.T_map_base[:, :2, 3], human.root_map[:, :2])
    np.testing.assert_allclose(view.origin[:2], np.round(human.root_map[:, :2].mean(axis=0), 2), atol=1e-9)
    assert "0 points" in info_markdown(view)
    app = app_of(bare_dataset)
    with Probe.open(app.url) as probe:
        probe.receive()
        nodes = nodes_added(probe.messages)
    assert nodes["/map/cloud"]["props"]["points"].size == 0
    assert nodes["/map/robot_path"]["props"]["points"].size == 0
    assert nodes["/map/robot"]["props"]["show_axes"] is False  # no robot axes walking along the person's root
    bones = np.asarray(nodes["/map/person/bones"]["props"]["points"]).reshape(-1, 2, 3)
    np.testing.assert_array_equal(bones, bone_segments(human.joints_map[0]))


def test_switching_between_sequences_of_a_building_reads_its_cloud_once(
    sim_dataset: Path, shared_dataset: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    shared = shared_dataset
    reads: Counter[str] = Counter()

    def counted(path: Path) -> Any:
        reads[str(path)] += 1
        return read_cloud(path)

    monkeypatch.setattr(env_module, "read_cloud", counted)
    ENVIRONMENTS.clear()
    views = [load_view(shared / s) for s in ("ha_f1_seq1", "ha_f1_seq2", "ha_f1_seq1")]
    assert list(reads.values()) == [1]
    np.testing.assert_array_equal(views[1].cloud.points_map, load_view(sim_dataset / "ha_f1_seq2").cloud.points_map)

"""What a real browser (headless Chromium, software WebGL) shows: the scene, not a blank page. One browser for
the module; each page is captured until it shows what it should (a few seconds each)."""

from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from realim.cli import cli
from realim.format.maps import OccupancyGrid
from realim.format.sequence import SequenceReader
from realim.palette import FREE_SHADE, HISTORY_RGB, OCCUPIED_SHADE, PERSON_RGB, UNKNOWN_SHADE
from realim.typing import NDArrayBool, NDArrayInt, NDArrayU8
from realim.viewer.app import ViewerConfig, open_viewer
from realim.viewer.browser import Page, chromium, chromium_available
from realim.viewer.scene import ground_texture
from realim.viewer.server import server_url, start_server, stop_server

pytestmark = pytest.mark.skipif(not chromium_available(), reason="headless Chromium is not installed")

WIDTH, HEIGHT = 960, 600
PANEL_X = WIDTH - 350  # viser's control panel covers the right of the window
MAX_POINTS = 60_000  # software WebGL draws a quarter of the test cloud several times faster
TOAST = (210, 320)  # Chromium's "software WebGL" notice (and its shadow) covers the top left: rows, columns


@pytest.fixture(scope="module")
def page() -> Iterator[Page]:
    with chromium(width=WIDTH, height=HEIGHT) as tab:
        yield tab


def rgb_of(png: Path) -> NDArrayInt:
    bgr = cv2.imread(str(png), cv2.IMREAD_COLOR)
    assert bgr is not None, f"{png} is not a readable image"
    return bgr[..., ::-1].astype(np.int16)


def near(pixels: NDArrayInt, rgb: tuple[int, ...] | NDArrayInt, tol: int) -> NDArrayBool:
    return np.abs(pixels - np.asarray(rgb, dtype=np.int16)).max(axis=-1) <= tol


def scene_of(png: Path) -> NDArrayInt:
    """The 3D view's pixels (left of the panel), (P, 3)."""
    return rgb_of(png)[:, :PANEL_X].reshape(-1, 3)


def cloud_share(scene: NDArrayInt, colors: NDArrayU8) -> float:
    """Fraction of pixels showing one of the cloud's tinted (not grey) colours."""
    tinted = np.unique(colors.astype(np.int16)[np.ptp(colors.astype(np.int16), axis=1) >= 12], axis=0)
    on_cloud = np.zeros(len(scene), dtype=bool)
    for rgb in tinted:
        on_cloud |= near(scene, rgb, 6)
    return float(on_cloud.mean())


def test_the_live_viewer_shows_cloud_map_skeleton_and_forecast(
    page: Page,
    sim_dataset: Path,
    test_sequence: str,
    baseline_files: dict[str, Path],
    free_port: Callable[[], int],
    tmp_path: Path,
) -> None:
    colors = SequenceReader(sim_dataset / test_sequence).cloud.colors

    def shows_all(png: Path) -> bool:
        scene = scene_of(png)
        return (
            (~near(scene, (255, 255, 255), 3)).mean() > 0.5  # not the blank page
            and cloud_share(scene, colors) > 0.02
            and near(scene, PERSON_RGB, 40).sum() >= 20  # the skeleton
            and near(scene, HISTORY_RGB, 40).sum() >= 20  # the forecast overlay's history
        )

    config = ViewerConfig(
        path=sim_dataset,
        sequence=test_sequence,
        predictions=(baseline_files["cv"],),
        port=free_port(),
        max_points=MAX_POINTS,
    )
    app = open_viewer(config)
    try:
        page.open(app.url)
        page.wait_for(tmp_path / "live.png", shows_all)
    finally:
        app.stop()


def occupied_in(png: Path) -> NDArrayBool:
    return near(map_view(png), (OCCUPIED_SHADE,) * 3, 12)


def map_view(png: Path) -> NDArrayInt:
    """The 3D view below and right of the toast, left of the panel."""
    return rgb_of(png)[TOAST[0] :, TOAST[1] : PANEL_X]


def test_the_ground_texture_lies_north_up_in_the_browser(
    page: Page, free_port: Callable[[], int], tmp_path: Path
) -> None:
    """A top view with +y up on screen: grid row 0 (smallest y) must be at the bottom, column 0 on the left."""
    data = np.zeros((40, 60), dtype=np.int8)
    data[:10, :15] = 100  # the corner at smallest x and smallest y
    tex = ground_texture(OccupancyGrid(data=data, resolution_m=0.1, origin_xy_m=(-3.0, -2.0)))
    server = start_server("127.0.0.1", free_port())
    try:
        server.scene.add_image(
            "/map", tex.image, tex.size_xy_m[0], tex.size_xy_m[1], format="png", position=(*tex.center_xy_m, 0.0)
        )
        server.initial_camera.position = (0.5, 0.0, 10.0)  # the map lands right of the toast, left of the panel
        server.initial_camera.look_at = (0.5, 0.0, 0.0)
        server.initial_camera.up = (0.0, 1.0, 0.0)
        png = tmp_path / "map.png"
        page.open(server_url(server))
        page.wait_for(png, lambda p: occupied_in(p).sum() > 200)
    finally:
        stop_server(server)
    occupied = occupied_in(png)
    rows, cols = np.nonzero(occupied)
    map_rows, map_cols = np.nonzero(occupied | near(map_view(png), (FREE_SHADE,) * 3, 4))
    top, bottom, left, right = map_rows.min(), map_rows.max(), map_cols.min(), map_cols.max()
    # the occupied block fills the bottom quarter and the left quarter of the drawn map
    assert np.median(rows) > top + 0.75 * (bottom - top) and np.median(cols) < left + 0.25 * (right - left)
    assert (right - left) / (bottom - top) == pytest.approx(60 / 40, rel=0.1)


def test_the_html_export_plays_from_disk_without_a_server(
    page: Page, sim_dataset: Path, test_sequence: str, tmp_path: Path
) -> None:
    out = tmp_path / "scene.html"
    args = [
        "view",
        str(sim_dataset),
        "--sequence",
        test_sequence,
        "--max-points",
        str(MAX_POINTS),
        "--export",
        str(out),
    ]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    colors = SequenceReader(sim_dataset / test_sequence).cloud.colors

    def shows_the_building(png: Path) -> bool:
        scene = scene_of(png)
        return cloud_share(scene, colors) > 0.01 and near(scene, (UNKNOWN_SHADE,) * 3, 4).mean() > 0.05

    page.open(out.as_uri())
    page.wait_for(tmp_path / "export.png", shows_the_building)

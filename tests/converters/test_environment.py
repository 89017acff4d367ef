import numpy as np
import pytest
from raw_recordings import converted, recording

from realim.converters.environment import map_from_cloud
from realim.errors import ConvertError
from realim.format.maps import FREE, OCCUPIED, UNKNOWN
from realim.format.sequence import read_complete_sequence
from realim.raw.rtabmap.grid import GridParams, grid_from_cells, local_grid
from realim.roundtrip import map_agreement
from realim.sim.building import make_building
from realim.sim.synth import building_specs


def test_grid_from_cells_votes_per_cell() -> None:
    ground = np.array([[0.02, 0.02], [0.03, 0.01], [0.07, 0.02], [0.07, 0.03], [0.08, 0.04]])
    obstacles = np.array([[0.07, 0.02], [0.12, 0.02]])
    grid = grid_from_cells(ground, obstacles, 0.05, min_obstacle_share=0.5)

    def at(x: float, y: float) -> int:
        return int(grid.value_at(np.array([x, y])))

    assert at(0.02, 0.02) == FREE and at(0.07, 0.02) == FREE and at(0.12, 0.02) == OCCUPIED
    assert at(0.5, 0.5) == UNKNOWN
    assert grid_from_cells(ground, obstacles, 0.05).value_at(np.array([0.07, 0.02])) == OCCUPIED
    with pytest.raises(ConvertError, match="no floor or obstacle points"):
        grid_from_cells(np.zeros((0, 2)), np.zeros((0, 2)), 0.05)


def test_local_grid_splits_by_height_and_range() -> None:
    p = GridParams(cell_m=0.05, range_min_m=0.6, range_max_m=6.0, ground_max_m=0.2, obstacle_max_m=2.0)
    pts = np.array([[1.0, 0.0, 0.01], [1.0, 0.0, 1.0], [1.0, 0.0, 2.5], [0.3, 0.0, 1.0], [7.0, 0.0, 1.0]])
    ground, obstacles = local_grid(pts, p)
    assert ground.shape == (1, 3) and obstacles.shape == (1, 3) and obstacles[0, 2] == pytest.approx(1.0)


def test_cloud_lies_on_the_building_and_maps_agree(tmp_path_factory: pytest.TempPathFactory) -> None:
    import open3d as o3d

    seq = read_complete_sequence(converted(tmp_path_factory, "formats"))
    truth = read_complete_sequence(recording(tmp_path_factory, "formats") / "truth")
    spec = building_specs(1, 3)[0]
    mesh = make_building(spec.code, spec.seed, params=spec.params).mesh
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor.from_numpy(np.asarray(mesh.vertices, np.float32)),
        o3d.core.Tensor.from_numpy(np.asarray(mesh.faces, np.uint32)),
    )
    dist = scene.compute_distance(o3d.core.Tensor.from_numpy(seq.cloud.points_map)).numpy()
    assert seq.cloud.points_map.shape[0] > 200  # 6 keyframes of a 160 x 120 camera, every 4th pixel
    assert np.quantile(dist, 0.95) < 0.05  # 95 % of points within 5 cm of the truth surfaces
    assert map_agreement(seq.grid, truth.grid) >= 0.9  # rtabmap's opt_map
    fallback = map_from_cloud(seq.cloud, GridParams(ground_max_m=0.2, obstacle_max_m=2.0))
    assert map_agreement(fallback, truth.grid) >= 0.8  # the map rasterised from the cloud instead

from pathlib import Path

import numpy as np
import pytest

from realim.errors import FormatError
from realim.format.maps import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, read_map, read_pgm, write_map


def small_grid() -> OccupancyGrid:
    data = np.full((40, 60), UNKNOWN, dtype=np.int8)
    data[5:35, 5:55] = OCCUPIED
    data[6:34, 6:54] = FREE
    data[20, 30] = OCCUPIED  # a pillar
    return OccupancyGrid(data=data, resolution_m=0.1, origin_xy_m=(-2.0, 1.0))


def test_round_trip_yaml_pgm(tmp_path: Path) -> None:
    grid = small_grid()
    write_map(grid, tmp_path / "map.yaml")
    back = read_map(tmp_path / "map.yaml")
    assert np.array_equal(back.data, grid.data)
    assert back.resolution_m == grid.resolution_m and back.origin_xy_m == grid.origin_xy_m


def test_pgm_is_top_row_first_like_map_saver(tmp_path: Path) -> None:
    grid = small_grid()
    write_map(grid, tmp_path / "map.yaml")
    pixels = read_pgm(tmp_path / "map.pgm")
    # the pillar at row 20 from the bottom is at image row H-1-20
    assert pixels[grid.shape[0] - 1 - 20, 30] == 0
    assert set(np.unique(pixels)) == {0, 205, 254}


def test_cell_lookup_and_centres() -> None:
    grid = small_grid()
    xy = grid.cell_centers(np.array([[20, 30]]))
    assert np.allclose(xy, [[-2.0 + 3.05, 1.0 + 2.05]])
    assert grid.value_at(xy)[0] == OCCUPIED
    assert grid.value_at(np.array([[100.0, 100.0]]))[0] == UNKNOWN


def test_clearance_matches_brute_force() -> None:
    grid = small_grid()
    field = grid.clearance_field()
    blocked = np.argwhere(~grid.free)
    rng = np.random.default_rng(0)
    for r, c in np.argwhere(grid.free)[rng.choice(grid.free.sum(), 25, replace=False)]:
        d = np.sqrt(((blocked - [r, c]) ** 2).sum(1)).min()
        assert field[r, c] == pytest.approx((d - 0.5) * grid.resolution_m)


def test_bad_yaml_and_pgm(tmp_path: Path) -> None:
    write_map(small_grid(), tmp_path / "map.yaml")
    (tmp_path / "bad.yaml").write_text("image: map.pgm\nresolution: -1\norigin: [0, 0, 0]\n")
    with pytest.raises(FormatError, match="'resolution' must be a positive number"):
        read_map(tmp_path / "bad.yaml")
    (tmp_path / "rot.yaml").write_text("image: map.pgm\nresolution: 0.1\norigin: [0, 0, 0.5]\n")
    with pytest.raises(FormatError, match="axis-aligned"):
        read_map(tmp_path / "rot.yaml")
    raw = (tmp_path / "map.pgm").read_bytes()
    (tmp_path / "map.pgm").write_bytes(raw[:-100])
    with pytest.raises(FormatError, match="truncated"):
        read_map(tmp_path / "map.yaml")
    (tmp_path / "map.pgm").write_bytes(b"P2\n2 2\n255\n0 0 0 0\n")
    with pytest.raises(FormatError, match="not a binary PGM"):
        read_map(tmp_path / "map.yaml")


def test_grid_rejects_wrong_dtype() -> None:
    with pytest.raises(ValueError, match="int8"):
        # float64 on purpose: the runtime dtype check is under test, so the call breaks the annotation
        OccupancyGrid(data=np.zeros((3, 3)), resolution_m=0.1, origin_xy_m=(0.0, 0.0))  # type: ignore[arg-type]

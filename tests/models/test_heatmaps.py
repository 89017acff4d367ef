import math

import numpy as np
import pytest
import torch

from realim.benchmark.localmap import cell_centers_actor
from realim.benchmark.protocol import load_protocol
from realim.errors import ModelError
from realim.models.heatmaps import (
    MapGeometry,
    binary_heatmaps,
    cell_coordinates,
    gaussian_heatmaps,
    label_heatmaps,
    label_mean,
    soft_argmax,
)

SPEC = load_protocol("realim-v1").local_map
GEO = MapGeometry.of(SPEC)


def test_soft_argmax_recovers_a_known_peak_at_the_local_maps_cell_centres() -> None:
    centres = torch.from_numpy(cell_centers_actor(SPEC))  # (40, 40, 2) [row = y, column = x], the map's own layout
    maps = torch.zeros(3, 40, 40)
    cells = [(10, 25), (0, 0), (39, 17)]
    for k, (row, col) in enumerate(cells):
        maps[k, row, col] = 1.0  # a sigmoid output at its maximum, everything else at 0
    xy = soft_argmax(maps, GEO, beta=100.0)
    expected = torch.stack([centres[r, c] for r, c in cells]).float()
    assert torch.allclose(xy, expected, atol=1e-5)


def test_soft_argmax_of_a_gaussian_returns_its_centre_and_a_flat_map_the_middle() -> None:
    xy = torch.tensor([[1.3, -0.7], [-2.5, 2.1]])  # at cell centres: 0.2 m cells from -4 m
    maps = gaussian_heatmaps(xy, GEO, std_cells=2.0)
    assert torch.allclose(soft_argmax(maps, GEO, beta=100.0), xy, atol=1e-4)
    assert torch.allclose(soft_argmax(torch.zeros(1, 40, 40), GEO), torch.zeros(1, 2), atol=1e-6)


def test_gaussian_heatmaps_are_the_authors_normal_density_in_cells() -> None:
    xy = torch.tensor([[1.0 + 0.1, -2.0 + 0.1]])  # centre of the cell at column 25, row 10
    g = gaussian_heatmaps(xy, GEO, std_cells=2.0)[0]
    peak = 1.0 / (2.0 * math.sqrt(2.0 * math.pi))
    assert g.shape == (40, 40) and float(g.max()) == pytest.approx(peak, rel=1e-6)  # 0.1995, not 1
    assert divmod(int(g.argmax()), 40) == (10, 25)
    assert float(g[10, 27]) == pytest.approx(peak * math.exp(-0.5 * 4 / 4), rel=1e-6)  # two cells: one std
    rows, cols = torch.meshgrid(torch.arange(40.0), torch.arange(40.0), indexing="ij")  # the 2-D density directly
    direct = peak * torch.exp(-0.5 * ((rows - 10) ** 2 + (cols - 25) ** 2) / 4)
    assert torch.allclose(g, direct, rtol=1e-5, atol=1e-12)
    far = gaussian_heatmaps(torch.tensor([[50.0, 0.0]]), GEO)[0]  # off the map: clipped to its edge
    assert int(far.argmax()) % 40 == 39


def test_binary_heatmaps_mark_the_cell_a_point_falls_in() -> None:
    xy = torch.tensor([[[0.0, 0.0], [-3.99, 3.99], [9.0, -9.0]]])
    b = binary_heatmaps(xy, GEO)
    assert b.shape == (1, 3, 40, 40) and torch.equal(b.sum((-1, -2)), torch.ones(1, 3))
    hits = [divmod(int(i), 40) for i in b.reshape(3, -1).argmax(-1)]
    assert hits == [(20, 20), (39, 0), (0, 39)]  # (row = y, column = x), clipped at the border
    uv = cell_coordinates(torch.tensor([0.1, -3.9]), GEO)
    assert torch.allclose(uv, torch.tensor([20.0, 0.0]))


def test_map_geometry_checks_its_values() -> None:
    assert GEO.cell_m == pytest.approx(0.2)
    with pytest.raises(ModelError, match="size and extent_m must be > 0"):
        MapGeometry(0, 4.0)


def test_heatmap_layout_matches_the_local_map_rows_and_columns() -> None:
    centres = cell_centers_actor(SPEC)
    row, col = 7, 31
    xy = torch.from_numpy(centres[row, col][None]).float()
    peak = np.unravel_index(int(gaussian_heatmaps(xy, GEO)[0].argmax()), (40, 40))
    assert tuple(int(i) for i in peak) == (row, col)


def test_labels_of_a_straight_walk_decode_to_the_walk_itself() -> None:
    """Regression: the actor's origin, and a straight walker's future (y = 0), lie on a boundary between two
    rows of the map centred on the actor; one-hot labels put every such position 0.1 m to one side, so a
    PathNet that reproduced its labels exactly was still about 0.1 m off. Gaussian labels decode to the walk."""
    x = torch.arange(1, 16) * 0.23  # 1.15 m/s at 5 Hz, along the heading
    walk = torch.stack([x, torch.zeros_like(x)], dim=-1)[None]  # (1, 15, 2)
    onehot = soft_argmax(label_heatmaps(walk, GEO, std_cells=0.0), GEO, beta=100.0)
    gaussian = soft_argmax(label_heatmaps(walk, GEO, std_cells=2.0), GEO, beta=100.0)
    onehot_mm = 1000 * (onehot - walk).norm(dim=-1)
    gaussian_mm = 1000 * (gaussian - walk).norm(dim=-1)
    assert float(onehot_mm.min()) >= 99.0  # at least the half cell across, whatever x is
    assert float(gaussian_mm.max()) < 10.0
    assert torch.equal(label_heatmaps(walk, GEO, std_cells=0.0), binary_heatmaps(walk, GEO))


def test_label_mean_is_the_labels_mean_value_per_cell() -> None:
    xy = torch.tensor([[0.3, -0.5]])  # well inside the map: nothing clipped
    for std in (0.0, 2.0):
        assert float(label_heatmaps(xy, GEO, std).mean()) == pytest.approx(label_mean(GEO, std), rel=1e-3)

"""Root heatmaps on the local map's cells and the soft-argmax back to positions (torch).

Cells follow the local map's layout (realim.benchmark.localmap): row = actor y, column = actor x, cell (i, j) covering
x in [-extent + j * cell, -extent + (j + 1) * cell). A position's continuous cell coordinate is
(x + extent) / cell - 0.5, so a point at a cell's centre sits exactly on it; the authors place Gaussians on
(x + extent) / cell and decode to cell corners, a half-cell (0.1 m) bias realim does not copy.
"""

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from realim.benchmark.protocol import LocalMapSpec
from realim.errors import ModelError

__all__ = [
    "MapGeometry",
    "binary_heatmaps",
    "cell_coordinates",
    "gaussian_heatmaps",
    "label_heatmaps",
    "label_mean",
    "soft_argmax",
]


@dataclass(frozen=True)
class MapGeometry:
    """The square of cells heatmaps live on.

    Attributes:
        size: cells per side.
        extent_m: half-width of the square, metres.
    """

    size: int
    extent_m: float

    def __post_init__(self) -> None:
        if self.size <= 0 or self.extent_m <= 0:
            msg = f"map geometry: size and extent_m must be > 0, got {self.size} and {self.extent_m}"
            raise ModelError(msg)

    @property
    def cell_m(self) -> float:
        """Edge of one cell, metres."""
        return 2.0 * self.extent_m / self.size

    @classmethod
    def of(cls, spec: LocalMapSpec) -> "MapGeometry":
        """The geometry of a protocol's local map."""
        return cls(size=spec.size, extent_m=spec.extent_m)


def cell_coordinates(xy_m: Tensor, geometry: MapGeometry) -> Tensor:
    """Continuous (column, row) cell coordinates of actor-frame positions, clipped to the map.

    Args:
        xy_m: (..., 2) positions in the actor frame, metres.

    Returns:
        (..., 2) coordinates in [0, size - 1]; integer values are cell centres.
    """
    return ((xy_m + geometry.extent_m) / geometry.cell_m - 0.5).clamp(0.0, geometry.size - 1.0)


def gaussian_heatmaps(xy_m: Tensor, geometry: MapGeometry, std_cells: float = 2.0) -> Tensor:
    """Gaussian heatmaps of positions, as the authors' `traj2map`: the normal density of the cell distance.

    The value is exp(Normal(0, std).log_prob(distance in cells)), so the peak is 1 / (std sqrt(2 pi))
    (0.1995 for std 2), not 1.

    Args:
        xy_m: (..., 2) positions in the actor frame, metres (outside the map: clipped to its edge).
        std_cells: standard deviation, cells.

    Returns:
        (..., size, size) heatmaps, [row = y, column = x].
    """
    uv = cell_coordinates(xy_m, geometry)
    cells = torch.arange(geometry.size, dtype=xy_m.dtype, device=xy_m.device)
    k = -0.5 / std_cells**2
    # separable: exp(k (du^2 + dv^2)) is the outer product of a row and a column profile (2 size exps, not size^2)
    over_columns = torch.exp(k * (cells - uv[..., 0, None]) ** 2)  # (..., size)
    over_rows = torch.exp(k * (cells - uv[..., 1, None]) ** 2) / (std_cells * math.sqrt(2.0 * math.pi))
    return over_rows[..., :, None] * over_columns[..., None, :]


def binary_heatmaps(xy_m: Tensor, geometry: MapGeometry) -> Tensor:
    """One-hot heatmaps: 1 on the cell each position falls in (clipped to the map), 0 elsewhere.

    Args:
        xy_m: (..., 2) positions in the actor frame, metres.

    Returns:
        (..., size, size) heatmaps, [row = y, column = x].
    """
    n = geometry.size
    idx = torch.floor((xy_m + geometry.extent_m) / geometry.cell_m).long().clamp(0, n - 1)
    flat = idx[..., 1] * n + idx[..., 0]
    out = torch.zeros((*xy_m.shape[:-1], n * n), dtype=xy_m.dtype, device=xy_m.device)
    out.scatter_(-1, flat[..., None], 1.0)
    return out.reshape(*xy_m.shape[:-1], n, n)


def label_heatmaps(xy_m: Tensor, geometry: MapGeometry, std_cells: float) -> Tensor:
    """PathNet's L_map labels of true positions: one-hot cells (std_cells 0, the authors') or Gaussians.

    The local map's square is centred on the actor, so its origin, and a straight walker's whole future (actor
    y = 0), lie on a boundary between two rows: a one-hot label puts it 0.1 m to one side, and the soft-argmax
    of the labels themselves is 95 mm off the truth at 0.5 s (docs/models.md, Diagnostics). A Gaussian of 2
    cells decodes to the position within 8 mm.

    Args:
        xy_m: (..., 2) positions in the actor frame, metres.
        std_cells: 0 for one-hot labels, else the Gaussian's standard deviation, cells.

    Returns:
        (..., size, size) labels in [0, 1], [row = y, column = x].
    """
    return binary_heatmaps(xy_m, geometry) if std_cells == 0 else gaussian_heatmaps(xy_m, geometry, std_cells)


def label_mean(geometry: MapGeometry, std_cells: float) -> float:
    """The mean value per cell of a label away from the map's edge: 1 / S^2 one-hot, std sqrt(2 pi) / S^2 Gaussian.

    (The normal density of the cell distance sums to std sqrt(2 pi) over the plane.)
    """
    mass = 1.0 if std_cells == 0 else std_cells * math.sqrt(2.0 * math.pi)
    return mass / geometry.size**2


def soft_argmax(maps: Tensor, geometry: MapGeometry, beta: float = 100.0) -> Tensor:
    """Expected cell centre under softmax(beta * map) over all cells, in metres (the authors' `map2traj`).

    Args:
        maps: (..., size, size) heatmaps, [row = y, column = x].
        beta: inverse temperature (authors: 100 on sigmoid outputs).

    Returns:
        (..., 2) actor-frame (x, y), metres.
    """
    n = geometry.size
    weights = torch.softmax(beta * maps.reshape(*maps.shape[:-2], n * n), dim=-1).reshape(maps.shape)
    centres = -geometry.extent_m + (torch.arange(n, dtype=maps.dtype, device=maps.device) + 0.5) * geometry.cell_m
    x = (weights.sum(-2) * centres).sum(-1)  # marginal over rows, then columns
    y = (weights.sum(-1) * centres).sum(-1)
    return torch.stack([x, y], dim=-1)

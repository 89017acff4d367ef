"""The project's colours: the paper's figure colours for forecasts, map shading and the height colour map.

Shared by the viewer and the static figures (`realim.figures`), so a window looks the same in both.
"""

from typing import Final

import numpy as np

from realim.typing import NDArrayFloat, NDArrayI8, NDArrayU8

__all__ = [
    "FREE_SHADE",
    "FRONT_CAMERA_RGB",
    "HISTORY_RGB",
    "OCCUPIED_SHADE",
    "PERSON_JOINT_RGB",
    "PERSON_PATH_RGB",
    "PERSON_RGB",
    "PREDICTION_NAMES",
    "PREDICTION_RGBS",
    "REAR_CAMERA_RGB",
    "RGB",
    "ROBOT_RGB",
    "TRUTH_RGB",
    "UNKNOWN_SHADE",
    "height_colors",
    "occupancy_shades",
    "prediction_name",
    "prediction_rgb",
]

RGB = tuple[int, int, int]

# The paper's figures: observed history green, prediction red, ground truth blue.
HISTORY_RGB: Final[RGB] = (30, 170, 60)
TRUTH_RGB: Final[RGB] = (60, 130, 255)
# One red-family colour per prediction file, in the order the files are given (then repeated), with its name.
PREDICTION_RGBS: Final[tuple[RGB, ...]] = ((225, 25, 25), (255, 130, 0), (200, 0, 160), (140, 0, 0), (255, 90, 150))
PREDICTION_NAMES: Final = ("red", "orange", "magenta", "dark red", "pink")
# The person as recorded (the truth being played back) and the robot.
PERSON_RGB: Final[RGB] = (30, 90, 230)
PERSON_JOINT_RGB: Final[RGB] = (10, 40, 140)
PERSON_PATH_RGB: Final[RGB] = (120, 150, 220)
ROBOT_RGB: Final[RGB] = (60, 60, 60)
REAR_CAMERA_RGB: Final[RGB] = (230, 120, 0)
FRONT_CAMERA_RGB: Final[RGB] = (0, 150, 150)

# Occupancy shading of the ground texture: unknown mid grey; free (0) to occupied (100) from light to dark.
UNKNOWN_SHADE: Final = 165
FREE_SHADE: Final = 245
OCCUPIED_SHADE: Final = 35

# Viridis at nine evenly spaced stops (matplotlib's table, rounded), enough for a smooth ramp by interpolation.
_VIRIDIS: Final = np.array(
    [
        [68, 1, 84],
        [71, 44, 122],
        [59, 81, 139],
        [44, 113, 142],
        [33, 144, 141],
        [39, 173, 129],
        [92, 200, 99],
        [170, 220, 50],
        [253, 231, 37],
    ],
    dtype=np.float64,
)


def prediction_rgb(k: int) -> RGB:
    """Colour of the k-th prediction file (0-based)."""
    return PREDICTION_RGBS[k % len(PREDICTION_RGBS)]


def prediction_name(k: int) -> str:
    """Name of the k-th prediction file's colour, for the legend."""
    return PREDICTION_NAMES[k % len(PREDICTION_NAMES)]


def height_colors(z_m: NDArrayFloat, *, low_pct: float = 2.0, high_pct: float = 98.0) -> NDArrayU8:
    """Viridis colours by height, stretched between two percentiles so outliers do not flatten the ramp.

    Args:
        z_m: (P,) heights in `map`, metres.
        low_pct: percentile mapped to the first colour.
        high_pct: percentile mapped to the last colour.

    Returns:
        (P, 3) uint8 RGB.
    """
    z = np.asarray(z_m, dtype=np.float64)
    if z.size == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    lo, hi = np.percentile(z, [low_pct, high_pct])
    u = np.clip((z - lo) / max(hi - lo, 1e-9), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    stops = np.arange(len(_VIRIDIS), dtype=np.float64)
    rgb = np.stack([np.interp(u, stops, _VIRIDIS[:, c]) for c in range(3)], axis=-1)
    return np.round(rgb).astype(np.uint8)


def occupancy_shades(data: NDArrayI8) -> NDArrayU8:
    """Grey level of each occupancy cell: -1 unknown mid grey, 0 (free) light to 100 (occupied) dark.

    Args:
        data: (H, W) int8 occupancy, -1 unknown, 0..100 percent.

    Returns:
        (H, W) uint8 grey levels.
    """
    p = np.clip(data.astype(np.float64), 0.0, 100.0) / 100.0
    shade = np.round(FREE_SHADE + p * (OCCUPIED_SHADE - FREE_SHADE)).astype(np.uint8)
    return np.where(data < 0, np.uint8(UNKNOWN_SHADE), shade)

"""Goal-directed walkers through a building: the root's motion, torso and head heading over time."""

from dataclasses import dataclass
from enum import IntEnum, unique

from realim.typing import NDArrayF64, NDArrayU8


@unique
class StyleCode(IntEnum):
    """Per-frame walking style (matches `realim.sequence.Style` by name)."""

    NORMAL = 0
    CRAB = 1
    VARYING_SPEED = 2


@dataclass(frozen=True)
class Walk:
    """Root motion of a simulated walker, sampled uniformly in time.

    Attributes:
        t_s: (N,) seconds from the start of the walk, uniform at `rate_hz`.
        root_xy_m: (N, 2) planned pelvis (hip-centre) position on the floor, `map`, metres.
        torso_yaw_rad: (N,) facing of the pelvis/torso in `map` (yaw about +z). Equals the direction of motion
            for normal walking; differs from it when crab-walking (side-stepping).
        head_yaw_rad: (N,) head yaw relative to the torso, radians (looking around).
        style: (N,) uint8 `StyleCode`.
        rate_hz: sampling rate.
    """

    t_s: NDArrayF64
    root_xy_m: NDArrayF64
    torso_yaw_rad: NDArrayF64
    head_yaw_rad: NDArrayF64
    style: NDArrayU8
    rate_hz: float

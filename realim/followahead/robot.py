"""The robot of the follow-ahead task: the rig's base as a unicycle, its limits, and the footprint check.

State (x, y, yaw) in `map` (metres, radians), control (v, w) in m/s and rad/s, the paper's model
Y_{t+1} = Y_t + B(yaw) u dt (supplementary, eq. 1), integrated exactly along the arc. The base drives forward
only (0 <= v <= v_max, |w| <= w_max) and its footprint (a disc) must stay on known-free cells of the map.
"""

import math
from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.errors import ConvertError
from realim.format.maps import OccupancyGrid
from realim.geometry import wrap_angle
from realim.raw.rig import RigProfile
from realim.typing import NDArrayBool, NDArrayF64, NDArrayFloat

__all__ = ["FreeSpace", "RobotModel", "safe_step", "unicycle_arc"]

_SLOWER: Final = (1.0, 0.5, 0.25)  # speed factors the safety layer tries before turning on the spot


@dataclass(frozen=True)
class RobotModel:
    """The base's footprint and limits (the rig profile's `base`).

    Attributes:
        footprint_radius_m: radius of the disc covering the base, metres.
        v_max_mps: top forward speed, m/s.
        w_max_rad_s: top turn rate, rad/s.
    """

    footprint_radius_m: float
    v_max_mps: float
    w_max_rad_s: float

    @classmethod
    def from_rig(cls, rig: RigProfile) -> "RobotModel":
        """The base of a rig profile.

        Raises:
            ConvertError: the profile has no `base` section.
        """
        if rig.base is None:
            msg = (
                f"rig {rig.name}: no 'base' section (footprint_radius_m, v_max_mps, w_max_rad_s), which the "
                "follow-ahead task drives by; add one as realim/raw/rigs/jiang2024.yaml has"
            )
            raise ConvertError(msg)
        b = rig.base
        return cls(b.footprint_radius_m, b.v_max_mps, b.w_max_rad_s)

    def clip(self, v_mps: float, w_rad_s: float) -> tuple[float, float]:
        """A command within the limits: 0 <= v <= v_max, |w| <= w_max."""
        return min(max(v_mps, 0.0), self.v_max_mps), min(max(w_rad_s, -self.w_max_rad_s), self.w_max_rad_s)


def unicycle_arc(pose: NDArrayFloat, v_mps: float, w_rad_s: float, dt_s: float, samples: int) -> NDArrayF64:
    """Poses along the exact unicycle arc of a constant command.

    Args:
        pose: (3,) start (x, y, yaw) in `map`, metres and radians.
        v_mps: forward speed.
        w_rad_s: turn rate.
        dt_s: duration.
        samples: poses returned, evenly spaced in time over (0, dt], the last at dt.

    Returns:
        (samples, 3) poses (x, y, yaw), yaw wrapped to (-pi, pi].
    """
    tau = dt_s * np.arange(1, samples + 1) / samples
    x0, y0, th0 = (float(c) for c in pose)
    th = th0 + w_rad_s * tau
    if abs(w_rad_s) < 1e-9:
        x, y = x0 + v_mps * tau * math.cos(th0), y0 + v_mps * tau * math.sin(th0)
    else:  # the integral of v (cos th, sin th) over the arc
        r = v_mps / w_rad_s
        x, y = x0 + r * (np.sin(th) - math.sin(th0)), y0 - r * (np.cos(th) - math.cos(th0))
    return np.stack([x, y, wrap_angle(th)], axis=-1)


@dataclass(frozen=True)
class FreeSpace:
    """Where the footprint may stand: every point of the disc on known-free cells of the map.

    The map's clearance field holds, per cell, the distance from its centre to the nearest cell that is not
    free. A point anywhere in a cell may lie up to one cell closer to a blocked cell than the field says (half a
    diagonal from the centre, plus the field's half-cell edge estimate), so a disc is clear where the field
    reaches radius + one cell: conservative by at most a cell (5 cm on Sim-IM's maps).
    """

    grid: OccupancyGrid
    radius_m: float

    def clear(self, xy_m: NDArrayFloat, *, extra_m: float = 0.0) -> NDArrayBool:
        """(...,) True where a footprint centred at (..., 2) points in `map` (metres) touches no blocked cell,
        with `extra_m` more room (the planner keeps some, so that its moves between lattice points are clear too)."""
        return np.asarray(self.grid.clearance_at(xy_m) >= self.radius_m + self.grid.resolution_m + extra_m)


def safe_step(
    pose: NDArrayFloat, v_mps: float, w_rad_s: float, dt_s: float, free: FreeSpace
) -> tuple[NDArrayF64, float]:
    """One control step with the footprint kept clear: the command, slowed down until its arc is clear.

    The arc is checked every half map cell. If no speed keeps it clear the robot turns on the spot, which a
    disc footprint always may (the pose it starts from is clear).

    Args:
        pose: (3,) current (x, y, yaw) in `map`, a clear pose.
        v_mps: commanded speed, within the limits.
        w_rad_s: commanded turn rate, within the limits.
        dt_s: step length.
        free: the footprint check.

    Returns:
        (3,) the pose after the step, and the speed actually driven.
    """
    for factor in _SLOWER:
        v = v_mps * factor
        samples = max(1, math.ceil(abs(v) * dt_s / (0.5 * free.grid.resolution_m)))
        arc = unicycle_arc(pose, v, w_rad_s, dt_s, samples)
        if bool(free.clear(arc[:, :2]).all()):
            return arc[-1], v
    return unicycle_arc(pose, 0.0, w_rad_s, dt_s, 1)[-1], 0.0

"""The myopic controller, the paper's lower bound: a Kalman estimate of the person now, and a reactive law.

The person's planar root is tracked by a constant-velocity Kalman filter (state x, y, vx, vy; white-acceleration
process noise), updated with each observed frame; nothing is forecast beyond the present. The robot aims at the
point `lead_m` ahead of the estimate along the estimated direction of motion, steering its desired velocity
(the person's estimated velocity plus a gain times the position error) and, when that is small, turning its rear
camera to the person.

This is realim's own small filter rather than realim.models.baselines.kalman: the controller needs the
filtered *current* state, updated online frame by frame, which the batch forecaster does not expose, and the
follow-ahead layer does not depend on the models layer.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from realim.followahead.robot import RobotModel
from realim.geometry import wrap_angle
from realim.typing import NDArrayF64, NDArrayFloat

__all__ = ["MyopicController", "MyopicParams", "PersonFilter"]


@dataclass(frozen=True)
class MyopicParams:
    """Gains of the myopic controller.

    Attributes:
        accel_std_m_s2: the filter's white-acceleration process noise, m/s^2.
        meas_std_m: the filter's measurement noise, m.
        position_gain_per_s: desired velocity per metre of position error, 1/s.
        heading_gain_per_s: turn rate per radian of heading error, 1/s.
        moving_mps: below this estimated person speed the lead direction is held.
        parked_mps: below this desired speed the robot turns its camera to the person instead of driving.
    """

    accel_std_m_s2: float = 1.0
    meas_std_m: float = 0.05
    position_gain_per_s: float = 1.5
    heading_gain_per_s: float = 3.0
    moving_mps: float = 0.3
    parked_mps: float = 0.2


@dataclass
class PersonFilter:
    """Constant-velocity Kalman filter on the person's planar root, `map` frame (metres, seconds)."""

    dt_s: float
    params: MyopicParams
    x: NDArrayF64 = field(default_factory=lambda: np.zeros(4))
    P: NDArrayF64 = field(default_factory=lambda: np.diag([1e-2, 1e-2, 1.0, 1.0]))
    started: bool = False

    def update(self, root_xy_m: NDArrayFloat) -> NDArrayF64:
        """Predict one step and correct with an observed (2,) root; returns the (4,) state (x, y, vx, vy)."""
        z = np.asarray(root_xy_m, dtype=np.float64)
        if not self.started:
            self.x, self.started = np.array([z[0], z[1], 0.0, 0.0]), True
            return self.x
        dt, p = self.dt_s, self.params
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        g = np.array([[0.5 * dt * dt, 0.0], [0.0, 0.5 * dt * dt], [dt, 0.0], [0.0, dt]])
        H = np.eye(2, 4)
        x = F @ self.x
        P = F @ self.P @ F.T + g @ g.T * p.accel_std_m_s2**2
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + np.eye(2) * p.meas_std_m**2)
        self.x = x + K @ (z - H @ x)
        self.P = (np.eye(4) - K @ H) @ P
        return self.x


@dataclass
class MyopicController:
    """The reactive follow-ahead law on the filtered person state.

    Attributes:
        robot: limits the commands are clipped to.
        lead_m: how far ahead of the person the robot aims, metres.
        filter: the person filter.
        heading_rad: the lead direction, yaw in `map` (held while the person stands).
        camera_yaw_rad: the rear camera's axis relative to the base's heading (pi: looking backward).
    """

    robot: RobotModel
    lead_m: float
    filter: PersonFilter
    heading_rad: float
    camera_yaw_rad: float = math.pi

    def command(self, pose: NDArrayFloat, root_xy_m: NDArrayFloat) -> tuple[float, float]:
        """(v, w) for the next step, given the robot's (3,) pose and the person's observed (2,) root now."""
        p = self.filter.params
        state = self.filter.update(root_xy_m)
        person, velocity = state[:2], state[2:]
        if float(np.linalg.norm(velocity)) > p.moving_mps:
            self.heading_rad = math.atan2(velocity[1], velocity[0])
        lead = np.array([math.cos(self.heading_rad), math.sin(self.heading_rad)])
        target = person + self.lead_m * lead
        desired = velocity + p.position_gain_per_s * (target - pose[:2])
        if float(np.linalg.norm(desired)) > p.parked_mps:
            aim = math.atan2(desired[1], desired[0])
            v = float(desired @ [math.cos(pose[2]), math.sin(pose[2])])
        else:  # parked: the rear camera turned to the person
            aim = math.atan2(person[1] - pose[1], person[0] - pose[0]) - self.camera_yaw_rad
            v = 0.0
        return self.robot.clip(v, p.heading_gain_per_s * float(wrap_angle(aim - pose[2])))

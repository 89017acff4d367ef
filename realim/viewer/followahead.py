"""The follow-ahead planner on one window, for the viewer (`realim view --followahead PRED`).

The robot is placed ahead of the person at the window's present (as every episode of the task starts,
realim.followahead.task.start_pose), the DP planner plans on the file's forecast of the window, and the robot
drives the window's future, replanning every frame on that forecast as it ages (the part still ahead): the
episode a hidden phase scores for a served window (realim.followahead.task.window_episode).
"""

from dataclasses import dataclass, field

from realim.followahead.task import Controller, TaskParams, TaskSetup, drive_episode, window_episode
from realim.format.dataset import DatasetReader
from realim.typing import NDArrayBool, NDArrayF64
from realim.viewer.forecasts import Forecasts

__all__ = ["WindowPlan", "WindowPlanner", "plan_readout"]


@dataclass(frozen=True)
class WindowPlan:
    """The follow-ahead planner on one window.

    Attributes:
        window: the window (flat index).
        plan: (T + 1, 3) the plan made at the window's present: lattice poses (x, y, yaw) of the base in `map`,
            one per DP stage, the first the robot's start pose; metres, radians.
        executed: (F + 1, 3) the base's poses at each frame from the present to the window's last future frame,
            `map`.
        detected: (F + 1,) True where the rear camera detects the person at those frames.
    """

    window: int
    plan: NDArrayF64
    executed: NDArrayF64
    detected: NDArrayBool


@dataclass
class WindowPlanner:
    """Plans windows of a set on one prediction file's forecasts (each building's setup made once).

    Attributes:
        dataset: the dataset of the windows (its maps are the buildings).
        forecasts: the windows and prediction files.
        file: which file's forecasts the planner uses (index into `forecasts.files`).
        params: the task's settings (the robot is the default rig's, jiang2024, as `realim followahead`'s).
    """

    dataset: DatasetReader
    forecasts: Forecasts
    file: int
    params: TaskParams = field(default_factory=TaskParams)
    _setups: dict[str, TaskSetup] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """The planner's forecast, as the panel names it."""
        return self.forecasts.files[self.file].label

    def setup(self, sequence_id: str) -> TaskSetup:
        """The robot, camera and lattice in a sequence's building.

        Raises:
            ConvertError: the rig profile gives no base.
        """
        if sequence_id not in self._setups:
            grid = self.dataset.sequence(sequence_id).grid
            self._setups[sequence_id] = TaskSetup.make(None, grid, self.params, self.forecasts.protocol)
        return self._setups[sequence_id]

    def plan(self, window: int) -> WindowPlan:
        """Plan and drive one window (about 15 plans of 15 ms)."""
        fc = self.forecasts
        seq = int(fc.seq_of_window[window])
        setup = self.setup(fc.sequence_ids[seq])
        episode = window_episode(fc.index, window)
        drive = drive_episode(setup, Controller.DP_FORECAST, fc.index.tracks[seq], episode, fc.files[self.file].joints)
        return WindowPlan(window=window, plan=drive.plans[0], executed=drive.poses, detected=drive.figures.detected)


def plan_readout(plan: WindowPlan, planner: WindowPlanner) -> str:
    """The panel's line on a window's plan (Markdown)."""
    lattice = planner.setup(planner.forecasts.sequence_ids[int(planner.forecasts.seq_of_window[plan.window])]).lattice
    stages = plan.plan.shape[0] - 1
    seen = int(plan.detected.sum())
    return (
        f"**Follow-ahead** (DP on {planner.label}): plan at the present, {stages} stages over "
        f"{stages * lattice.dt_stage_s:.1f} s (**gold** arrows); driven over the window's future, replanned each "
        f"frame (**purple**): person detected in {seen} of {plan.detected.size} frames"
    )

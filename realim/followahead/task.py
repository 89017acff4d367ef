"""The follow-ahead task: the person replays a recorded track, the robot drives ahead of them under each of the
three controllers, and the rear camera's view is scored (the paper's Table III).

The person does not react to the robot. Every stride-1 window of the scored set gives one control step: at the
window's last history frame (the robot's "now") the controller sees the history, the DP + forecast planner the
prediction file's forecast of that window, the DP + ground truth planner the window's true future. Runs of
consecutive windows are episodes: each starts with the robot placed ahead of the person (the same pose for all
three controllers) and scores every frame of the run.

A hidden phase of the benchmark server serves only windows far apart (realim.benchmark.hidden): there each served
window is an episode of its own, from its "now" to the end of its future, and both DP planners replan every frame
on that one window's future as it ages (the part still ahead, the person held at its end).
"""

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum, unique
from pathlib import Path
from typing import Final

import numpy as np

from realim import __version__
from realim.benchmark.prediction import Prediction, read_prediction
from realim.benchmark.protocol import Protocol
from realim.benchmark.windows import ResampledTrack, WindowIndex, split_index
from realim.errors import ProtocolError, SubmissionError
from realim.followahead.body import BodyParams, FrameFigures, view_figures
from realim.followahead.dp import DPParams, Lattice, build_lattice, plan_dp
from realim.followahead.myopic import MyopicController, MyopicParams, PersonFilter
from realim.followahead.robot import FreeSpace, RobotModel, safe_step
from realim.followahead.table import CONTROLLERS, FollowAheadRecord, SequenceFigures, summarise
from realim.followahead.view import ViewModel
from realim.format.dataset import DatasetReader
from realim.format.maps import OccupancyGrid
from realim.format.skeleton import NUM_JOINTS, ROOT, Joint
from realim.geometry import wrap_angle
from realim.raw.rig import RigProfile, load_rig
from realim.typing import NDArrayF64, NDArrayFloat, NDArrayInt

__all__ = [
    "Controller",
    "Drive",
    "Episode",
    "TaskParams",
    "TaskSetup",
    "check_task",
    "drive_episode",
    "episodes_of",
    "person_yaw",
    "score_followahead",
    "served_episodes",
    "start_pose",
    "window_episode",
]


@unique
class Controller(StrEnum):
    """The three controllers of Table III."""

    MYOPIC = "myopic"
    DP_FORECAST = "dp_forecast"
    DP_TRUTH = "dp_truth"


@dataclass(frozen=True)
class TaskParams:
    """Settings of the task (the paper states none of them; docs/followahead.md gives the reasons).

    Attributes:
        dp: the planner's lattice and costs.
        myopic: the myopic controller's filter and gains.
        body: the detection rule and raster of the view figures.
        episode_s: longest episode: the robot is placed ahead of the person afresh this often, so that one lost
            person costs the frames until the next start rather than the rest of the sequence, seconds.
    """

    dp: DPParams = field(default_factory=DPParams)
    myopic: MyopicParams = field(default_factory=MyopicParams)
    body: BodyParams = field(default_factory=BodyParams)
    episode_s: float = 20.0


@dataclass(frozen=True)
class TaskSetup:
    """What every episode of one building shares.

    Attributes:
        robot: the base.
        view: the rear camera in the building.
        free: the footprint check on the building's map.
        lattice: the DP lattice.
        params: the task settings.
        protocol: the protocol: its rate is the control rate, its windows the forecasts' history and future.
    """

    robot: RobotModel
    view: ViewModel
    free: FreeSpace
    lattice: Lattice
    params: TaskParams
    protocol: Protocol

    @classmethod
    def make(cls, rig: RigProfile | None, grid: OccupancyGrid, params: TaskParams, protocol: Protocol) -> "TaskSetup":
        """The setup of a rig (None: the default profile, jiang2024) in a building under a protocol.

        Raises:
            ConvertError: the rig profile gives no base.
        """
        rig = rig or load_rig()
        robot = RobotModel.from_rig(rig)
        view = ViewModel(rig.rear.mounted, grid)
        lattice = build_lattice(params.dp, robot, view, 1.0 / protocol.rate_hz)
        return cls(robot, view, FreeSpace(grid, robot.footprint_radius_m), lattice, params, protocol)

    @property
    def frame_dt_s(self) -> float:
        """The protocol's frame period: one control step, seconds."""
        return 1.0 / self.protocol.rate_hz

    @property
    def lead_m(self) -> float:
        """Distance from the person's root to the base's centre that puts them head to foot in the image."""
        return self.lattice.fit_m + float(np.linalg.norm(self.view.mount_xy_m))


@dataclass(frozen=True)
class Episode:
    """A run of consecutive windows of one sequence.

    Attributes:
        frames: (n,) the protocol-grid frames the robot acts at, consecutive.
        windows: (n,) the flat index (row of the prediction) of the window whose future the planners use at each
            frame.
        lags: (n,) frames from that window's last history frame to the frame; None: all 0 (every frame is its
            own window's "now", as with stride-1 windows).
    """

    frames: NDArrayInt
    windows: NDArrayInt
    lags: NDArrayInt | None = None


@dataclass(frozen=True)
class Drive:
    """One controller on one episode.

    Attributes:
        poses: (n, 3) the robot's (x, y, yaw) in `map` at each frame, metres and radians.
        commands: (n - 1, 2) the (v, w) driven between frames (after the safety layer), m/s and rad/s.
        plans: (n - 1, T + 1, 3) the DP's planned lattice poses at each step (empty for the myopic controller).
        figures: the view figures of each frame.
    """

    poses: NDArrayF64
    commands: NDArrayF64
    plans: NDArrayF64
    figures: FrameFigures


def episodes_of(index: WindowIndex, seq: int, max_frames: int) -> list[Episode]:
    """The episodes of a sequence of the index: its runs of consecutive window starts, cut every `max_frames`.

    Raises:
        ValueError: `max_frames` is under 2.
    """
    if max_frames < 2:
        msg = f"episodes need at least 2 frames, got max_frames={max_frames}"
        raise ValueError(msg)
    starts = index.starts[seq]
    flat = index.offsets[seq] + np.arange(starts.size)
    gaps = np.flatnonzero(np.diff(starts) != 1) + 1
    run_start = np.concatenate([[0], gaps])
    run_of = np.repeat(np.arange(run_start.size), np.diff(np.concatenate([run_start, [starts.size]])))
    # a new episode at every gap and every max_frames frames into a run
    breaks = (
        np.flatnonzero(np.diff((np.arange(starts.size) - run_start[run_of]) // max_frames + run_of * starts.size)) + 1
    )
    now = index.protocol.history - 1
    return [
        Episode(frames=s + now, windows=w)
        for s, w in zip(np.split(starts, breaks), np.split(flat, breaks), strict=True)
    ]


def person_yaw(joints_map: NDArrayFloat, before_xy_m: NDArrayFloat, fallback_rad: float) -> NDArrayF64:
    """The person's facing at each frame: the hips' normal where known, else the direction of motion.

    Args:
        joints_map: (T, 18, 3) the person's joints (NaN limbs allowed, e.g. path-only forecasts), `map`.
        before_xy_m: (2,) the root just before the first frame (motion is measured from it).
        fallback_rad: the facing before the first frame, held while the person stands and the hips are unknown.

    Returns:
        (T,) yaw in `map`, radians.
    """
    j = np.asarray(joints_map, dtype=np.float64)
    hips = j[:, Joint.LEFT_HIP, :2] - j[:, Joint.RIGHT_HIP, :2]
    facing = np.stack([hips[:, 1], -hips[:, 0]], axis=-1)
    hips_ok = np.isfinite(facing).all(-1) & (np.linalg.norm(np.nan_to_num(facing), axis=-1) > 1e-3)
    roots = np.concatenate([np.asarray(before_xy_m, dtype=np.float64)[None], j[:, ROOT, :2]])
    step = np.diff(roots, axis=0)
    moving = np.linalg.norm(step, axis=-1) > 0.02  # 2 cm per frame: 0.1 m/s at 5 Hz
    out, last = np.empty(j.shape[0]), fallback_rad
    for t in range(j.shape[0]):
        if hips_ok[t]:
            last = math.atan2(facing[t, 1], facing[t, 0])
        elif moving[t]:
            last = math.atan2(step[t, 1], step[t, 0])
        out[t] = last
    return out


def start_pose(setup: TaskSetup, person_xy_m: NDArrayFloat, person_yaw_rad: float) -> NDArrayF64:
    """The robot's first pose: `lead_m` ahead of the person, rear camera on them, on a clear spot.

    Tried in order: straight ahead, then turned ever further to either side, then ever closer or farther.

    Raises:
        ProtocolError: no clear spot within 3 m of the person (they stand in a wall on this map).
    """
    p = np.asarray(person_xy_m, dtype=np.float64)
    leads = setup.lead_m * np.array([1.0, 0.8, 1.25, 0.6, 1.5])
    turns = np.concatenate([[0.0], np.repeat(np.arange(1, 13) * (math.pi / 12), 2) * np.tile([1, -1], 12)])
    for lead in leads:
        yaw = person_yaw_rad + turns
        xy = p + lead * np.stack([np.cos(yaw), np.sin(yaw)], -1)
        ok = np.flatnonzero(setup.free.clear(xy))
        if ok.size:
            x, y = xy[ok[0]]
            facing = math.atan2(p[1] - y, p[0] - x) - setup.view.axis_yaw_rad
            return np.array([x, y, float(wrap_angle(facing))])
    msg = f"no clear place for the robot near the person at ({p[0]:.2f}, {p[1]:.2f}) m on the sequence's map"
    raise ProtocolError(msg)


def window_episode(index: WindowIndex, window: int) -> Episode:
    """One window driven alone: from its last history frame to its last future frame, every frame planned on
    that window's future (the part still ahead).

    Args:
        index: the window index.
        window: the window's flat index (its row in a prediction).
    """
    _, start = index.locate(np.array([window]))
    lags = np.arange(index.protocol.future + 1)
    return Episode(frames=int(start[0]) + index.protocol.history - 1 + lags, windows=np.full(lags.size, window),
                   lags=lags)  # fmt: skip


def served_episodes(index: WindowIndex, seq: int) -> list[Episode]:
    """The episodes of a sequence whose windows are far apart (a hidden phase's): each window alone
    (`window_episode`)."""
    first = int(index.offsets[seq])
    return [window_episode(index, first + i) for i in range(index.starts[seq].size)]


def _ahead(future: NDArrayFloat, lag: int) -> NDArrayFloat:
    """The part of a (F, 18, 3) future still ahead `lag` frames after its "now", the last frame held to length F."""
    if lag == 0:
        return future
    return np.concatenate([future[lag:], np.repeat(future[-1:], lag, axis=0)])


StepLaw = Callable[[int, NDArrayF64], tuple[float, float, NDArrayF64 | None]]


def _stage_future(
    setup: TaskSetup, future: NDArrayFloat, before_xy: NDArrayF64, yaw0: float
) -> tuple[NDArrayF64, NDArrayF64]:
    """The person's (T, 2) roots and (T,) facings at the DP's stages, from a (F, 18, 3) future."""
    f = setup.lattice.params.stage_frames
    yaw = person_yaw(future, before_xy, yaw0)
    rows = np.arange(f - 1, future.shape[0], f)
    return np.asarray(future[rows, ROOT, :2], dtype=np.float64), yaw[rows]


def drive_episode(
    setup: TaskSetup,
    controller: Controller,
    track: ResampledTrack,
    episode: Episode,
    forecasts: NDArrayFloat | None = None,
) -> Drive:
    """Drive one controller through an episode and score its view.

    Args:
        setup: the robot, camera and map.
        controller: which controller drives.
        track: the sequence's track on the protocol grid (the person replayed, the truth of the future).
        episode: the frames to act at.
        forecasts: (W, F, 18, 3) the prediction file's forecasts in window order; needed by DP_FORECAST.
    """
    joints = track.joints_map
    root = joints[:, ROOT, :2].astype(np.float64)
    frames = episode.frames
    t0 = int(frames[0])
    yaw0 = float(person_yaw(joints[t0 : t0 + 1], root[t0 - 1], 0.0)[0])
    pose = start_pose(setup, root[t0], yaw0)
    law = _law(setup, controller, track, episode, forecasts, yaw0)
    n = frames.size
    poses, commands, plans = np.empty((n, 3)), np.zeros((max(n - 1, 0), 2)), []
    for i in range(n):
        poses[i] = pose
        if i == n - 1:
            break
        v, w, plan = law(i, pose)
        pose, v_driven = safe_step(pose, v, w, setup.frame_dt_s, setup.free)
        commands[i] = (v_driven, w)
        if plan is not None:
            plans.append(plan)
    figures = view_figures(poses, joints[frames], setup.view, setup.params.body)
    plan_shape = (0, setup.protocol.future // setup.lattice.params.stage_frames + 1, 3)
    return Drive(
        poses=poses, commands=commands, plans=np.stack(plans) if plans else np.zeros(plan_shape), figures=figures
    )


def _law(
    setup: TaskSetup,
    controller: Controller,
    track: ResampledTrack,
    episode: Episode,
    forecasts: NDArrayFloat | None,
    yaw0: float,
) -> StepLaw:
    """The step law of a controller: (step, pose) -> (v, w, the planned poses or None)."""
    joints = track.joints_map
    root = joints[:, ROOT, :2].astype(np.float64)
    frames = episode.frames
    if controller is Controller.MYOPIC:
        flt = PersonFilter(setup.frame_dt_s, setup.params.myopic)
        first = int(frames[0])
        for t in range(first - setup.protocol.history + 1, first):  # the first window's history, as forecasters see it
            flt.update(root[t])
        law = MyopicController(setup.robot, setup.lead_m, flt, yaw0, setup.view.axis_yaw_rad)

        def myopic(i: int, pose: NDArrayF64) -> tuple[float, float, NDArrayF64 | None]:
            v, w = law.command(pose, root[frames[i]])
            return v, w, None

        return myopic
    if controller is Controller.DP_FORECAST and forecasts is None:
        msg = "the DP + forecast controller needs the prediction's forecasts"
        raise ValueError(msg)

    lags = np.zeros(frames.size, dtype=np.int64) if episode.lags is None else episode.lags

    def dp(i: int, pose: NDArrayF64) -> tuple[float, float, NDArrayF64 | None]:
        t, lag = int(frames[i]), int(lags[i])
        if controller is Controller.DP_FORECAST:
            future = np.asarray(forecasts[episode.windows[i]])  # type: ignore[index]
        else:  # the same window's true future: the bound differs from the forecast only in what it knows
            future = joints[t - lag + 1 : t - lag + 1 + setup.protocol.future]
        ahead = _ahead(future, lag)
        now_yaw = float(person_yaw(joints[t : t + 1], root[t - 1], yaw0)[0])
        xy, yaw = _stage_future(setup, ahead, root[t], now_yaw)
        plan = plan_dp(setup.lattice, setup.view, setup.free, setup.robot, pose, xy, yaw)
        return plan.v_mps, plan.w_rad_s, plan.poses

    return dp


def _checked_prediction(
    prediction: Path | Prediction, dataset: DatasetReader, split: str, set_name: str, index: WindowIndex
) -> Prediction:
    """The prediction, validated against the set's stride-1 windows and made for this dataset."""
    ids = index.window_ids()
    if isinstance(prediction, Prediction):
        where, pred = "prediction", prediction
        if not np.array_equal(pred.window_ids, ids):
            msg = f"prediction: not the {ids.size} windows of {split}/{set_name} in order; read it with read_prediction"
            raise SubmissionError(msg)
    else:
        where = str(prediction)
        pred = read_prediction(prediction, protocol=index.protocol, expected_ids=ids, split=split, set_name=set_name)
    made_for = (pred.metadata.get("dataset") or {}).get("name")
    if made_for != dataset.name:
        msg = f"{where}: made for dataset '{made_for}', scoring dataset '{dataset.name}'; predict again on it"
        raise SubmissionError(msg)
    return pred


def check_task(dataset: DatasetReader, index: WindowIndex, rig: RigProfile | None = None) -> RigProfile:
    """Check that a set can be scored on the task at all, before any prediction is read.

    Returns:
        The rig (the default profile, jiang2024, if None).

    Raises:
        ProtocolError: the set has no windows, or a sequence has no skeleton.
        ConvertError: the rig profile gives no base.
    """
    rig = rig or load_rig()
    RobotModel.from_rig(rig)
    if len(index) == 0:
        msg = f"no windows to drive under protocol '{index.protocol.name}'"
        raise ProtocolError(msg)
    for seq_id in index.sequence_ids:
        joints = dataset.sequence(seq_id).meta.joints_present
        if len(joints) < NUM_JOINTS:
            msg = f"sequence {seq_id} is path-only (joints {list(joints)}); the view needs a skeleton"
            raise ProtocolError(msg)
    return rig


BOUNDS: Final = (Controller.MYOPIC, Controller.DP_TRUTH)


def score_followahead(
    prediction: Path | Prediction,
    dataset: DatasetReader,
    split: str,
    set_name: str,
    protocol: Protocol,
    *,
    rig: RigProfile | None = None,
    params: TaskParams | None = None,
    served: WindowIndex | None = None,
    bounds: FollowAheadRecord | None = None,
) -> FollowAheadRecord:
    """The follow-ahead task score of a prediction file: Table III's figures for the three controllers.

    Reads only; deterministic (the same inputs give the same record).

    Args:
        prediction: a prediction file (validated here, as `realim score` does), or one read_prediction returned
            for the same windows.
        dataset: the dataset the file forecasts.
        split: the split name (or split file).
        set_name: the scored set ("test").
        protocol: the protocol the file was made for; its stride must be 1 (the robot acts every frame) unless
            `served` is given.
        rig: the robot (base and rear camera); the default profile, jiang2024, if None.
        params: the task settings; the defaults if None.
        served: the windows a hidden phase serves (realim.benchmark.hidden.hidden_index), far apart: each is
            driven alone from its last history frame to its last future frame (`served_episodes`) and the file
            must hold exactly these windows. None: every stride-1 window of the set, in runs (`episodes_of`).
        bounds: an earlier record of the same windows and settings: its myopic and ground-truth rows, which do
            not depend on the file, are copied instead of driven again (the server's cache).

    Returns:
        The JSON-ready record (schemas/followahead.schema.json).

    Raises:
        ProtocolError: the protocol's stride is not 1 (without `served`), the set has no windows, or a sequence
            has no skeleton.
        SubmissionError: the file fails validation, or was made for another dataset.
        ConvertError: the rig profile gives no base.
        ValueError: `bounds` is a record of other windows or settings.
    """
    if served is None and protocol.stride != 1:
        msg = f"protocol '{protocol.name}' has stride {protocol.stride}; follow-ahead acts every frame (stride 1)"
        raise ProtocolError(msg)
    params = params or TaskParams()
    index = split_index(dataset, split, set_name, protocol) if served is None else served
    if len(index) == 0:
        msg = f"split '{split}' set '{set_name}' has no windows under protocol '{protocol.name}'"
        raise ProtocolError(msg)
    rig = check_task(dataset, index, rig)
    pred = _checked_prediction(prediction, dataset, split, set_name, index)
    drive = [c for c in Controller if bounds is None or c not in BOUNDS]
    overall: dict[Controller, list[FrameFigures]] = {c: [] for c in drive}
    per_sequence: dict[str, SequenceFigures] = {}
    settings: dict[str, object] = {}
    for s, seq_id in enumerate(index.sequence_ids):
        setup = TaskSetup.make(rig, dataset.sequence(seq_id).grid, params, protocol)
        settings = settings or {**_settings(setup, rig), "windows": "served" if served is not None else "every"}
        if served is None:
            episodes = episodes_of(index, s, max(2, round(params.episode_s * protocol.rate_hz)))
        else:
            episodes = served_episodes(index, s)
        track = index.tracks[s]
        figs = {c: [drive_episode(setup, c, track, ep, pred.joints).figures for ep in episodes] for c in drive}
        for c in drive:
            overall[c] += figs[c]
        rows = {c.value: summarise(figs[c]) for c in drive}
        if bounds is not None:
            rows |= {c.value: bounds["per_sequence"][seq_id][c.value] for c in BOUNDS}  # type: ignore[literal-required]
        per_sequence[seq_id] = {
            "frames": int(sum(ep.frames.size for ep in episodes)),
            "episodes": len(episodes),
            "myopic": rows["myopic"],
            "dp_forecast": rows["dp_forecast"],
            "dp_truth": rows["dp_truth"],
        }
    summary = {c.value: summarise(overall[c]) for c in drive}
    if bounds is not None:
        _check_bounds(bounds, per_sequence, settings, protocol)
        summary |= {c.value: bounds["overall"][c.value] for c in BOUNDS}
    return {
        "task": "realim-followahead",
        "protocol": protocol.name,
        "protocol_sha256": protocol.sha256,
        "split": split,
        "set": set_name,
        "dataset": {"name": dataset.name, "version": str(dataset.manifest.get("version", ""))},
        "method": str(pred.metadata.get("method", "")),
        "oracle": bool(pred.metadata.get("oracle", False)),
        "rig": rig.name,
        "frames": sum(f["frames"] for f in per_sequence.values()),
        "episodes": sum(f["episodes"] for f in per_sequence.values()),
        "overall": {key: summary[key] for key in CONTROLLERS},
        "per_sequence": per_sequence,
        "settings": settings,
        "scorer": {"name": "realim", "version": __version__},
    }


def _check_bounds(
    bounds: FollowAheadRecord, per_sequence: dict[str, SequenceFigures], settings: dict[str, object], protocol: Protocol
) -> None:
    """Refuse bounds taken from a record of other windows, settings, protocol or scorer version."""
    same = (
        bounds["protocol_sha256"] == protocol.sha256
        and bounds["settings"] == settings
        and bounds["scorer"]["version"] == __version__
        and {k: (v["frames"], v["episodes"]) for k, v in bounds["per_sequence"].items()}
        == {k: (v["frames"], v["episodes"]) for k, v in per_sequence.items()}
    )
    if not same:
        msg = "bounds: the record is of other windows, settings, protocol or scorer version; drive the bounds afresh"
        raise ValueError(msg)


def _settings(setup: TaskSetup, rig: RigProfile) -> dict[str, object]:
    """The settings a record states: the task's parameters and what the lattice derived from the rig."""
    lat = setup.lattice
    return {
        **dataclasses.asdict(setup.params),
        "lattice": {
            "states": [lat.offsets_m.shape[0], lat.offsets_m.shape[1], lat.yaw_rad.size],
            "stages": setup.protocol.future // lat.params.stage_frames,
            "stage_s": round(lat.dt_stage_s, 6),
            "max_cells_per_stage": lat.n_max,
            "max_yaw_bins_per_stage": lat.dk_max,
        },
        "camera": {
            "half_fov_deg": round(math.degrees(lat.half_fov_rad), 2),
            "head_to_foot_m": round(lat.fit_m, 3),
        },
        "robot": dataclasses.asdict(setup.robot),
        "rig": rig.name,
    }

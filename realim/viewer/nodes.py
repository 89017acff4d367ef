"""The viser scene of one sequence: nodes added once, then only small properties change as the timeline moves.

Scene tree (every node under `/map`, which is shifted by `-origin` so the browser sees small coordinates):

    /map/cloud                  point cloud (float32), colour by rgb or height
    /map/occupancy              the occupancy map as a ground texture, just under the floor
    /map/robot_path             the robot's trajectory
    /map/robot                  the robot base at the current frame (axes)
    /map/robot/rear_camera      rear (person-facing) camera frustum
    /map/robot/front_camera     front camera frustum
    /map/person_path            the person's root track
    /map/person/bones           the skeleton at the current frame: one line-segment node (19 bones)
    /map/person/joints          its joints
    /map/forecast/history       selected window: observed history (green)
    /map/forecast/truth         selected window: true future (blue)
    /map/forecast/prediction_K  selected window: the K-th prediction file's forecast (red family)
    /map/followahead/plan       selected window: the follow-ahead DP plan at its present, poses as arrows (gold)
    /map/followahead/executed   selected window: the robot's poses as it drives the window's future (purple)
"""

from dataclasses import dataclass
from enum import StrEnum, unique
from typing import Final

import numpy as np
import viser

from realim import palette
from realim.format.camera import MountedCamera
from realim.format.skeleton import ROOT
from realim.typing import NDArrayF32
from realim.viewer.followahead import WindowPlan
from realim.viewer.forecasts import Forecasts
from realim.viewer.scene import (
    bone_segments,
    decimate_path,
    fill_missing,
    forecast_segments,
    frustum_fov_aspect,
    ground_texture,
    polyline_segments,
    pose_arrows,
    viewpoint,
    wxyz_position,
)
from realim.viewer.source import SequenceView

__all__ = [
    "EXECUTED_RGB",
    "FLOOR_OFFSET_M",
    "FRUSTUM_SCALE_M",
    "PATH_STEP_M",
    "PLAN_RGB",
    "ROOT_NODE",
    "WINDOW_LAYERS",
    "ColorMode",
    "ForecastNodes",
    "Layer",
    "PlanNodes",
    "SequenceNodes",
    "skeleton_frames",
]

ROOT_NODE = "/map"
PATH_STEP_M = 0.05  # trajectories keep a point every 5 cm of path
FLOOR_OFFSET_M = 0.02  # the ground texture lies this far under z = 0, so floor points stay visible on top
FRUSTUM_SCALE_M = 0.25
PLAN_RGB: Final[palette.RGB] = (235, 175, 0)  # the follow-ahead plan's poses, gold
EXECUTED_RGB: Final[palette.RGB] = (130, 50, 210)  # the poses the robot drove, purple


@unique
class ColorMode(StrEnum):
    """How the cloud is coloured."""

    RGB = "rgb"
    HEIGHT = "height"


@unique
class Layer(StrEnum):
    """Toggleable layers (forecast prediction files are toggled one by one besides these)."""

    CLOUD = "point cloud"
    OCCUPANCY = "occupancy map"
    ROBOT_PATH = "robot path"
    ROBOT = "robot + cameras"
    PERSON_PATH = "person path"
    PERSON = "person skeleton"
    HISTORY = "forecast history"
    TRUTH = "forecast truth"
    PLAN = "follow-ahead plan"


WINDOW_LAYERS: Final = (Layer.HISTORY, Layer.TRUTH, Layer.PLAN)  # drawn only while a window is selected


def skeleton_frames(n: int, rate_hz: float) -> tuple[int, ...]:
    """Frames drawn as whole skeletons in a forecast of `n` frames: one a second, counted back from the last."""
    step = max(1, round(rate_hz))
    return tuple(sorted(range(n - 1, -1, -step)))


@dataclass(frozen=True)
class ForecastNodes:
    """Handles of the forecast overlay."""

    history: viser.LineSegmentsHandle
    truth: viser.LineSegmentsHandle
    predictions: tuple[viser.LineSegmentsHandle, ...]


@dataclass(frozen=True)
class PlanNodes:
    """Handles of the follow-ahead overlay: its group (the layer) and its two sets of arrows."""

    group: viser.FrameHandle
    plan: viser.LineSegmentsHandle
    executed: viser.LineSegmentsHandle


class SequenceNodes:
    """The scene nodes of one sequence and the updates that move them."""

    def __init__(self, scene: viser.SceneApi, view: SequenceView, forecasts: Forecasts | None, *,
                 point_size_m: float = 0.04, followahead: bool = False) -> None:  # fmt: skip
        """Add every node of a sequence to a scene.

        Args:
            scene: the server's (or a client's) scene.
            view: the sequence.
            forecasts: windows and prediction files to overlay, or None.
            point_size_m: initial point size of the cloud, metres.
            followahead: add the follow-ahead plan's nodes (with forecasts only).
        """
        self.view = view
        self.forecasts = forecasts
        self._rgb = view.cloud.colors
        self._height_rgb: np.ndarray | None = None
        self.root = scene.add_frame(ROOT_NODE, show_axes=False, position=-view.origin)
        self.cloud = scene.add_point_cloud(
            f"{ROOT_NODE}/cloud", view.cloud.points_map, self._rgb, point_size=point_size_m, precision="float32",
            point_shading="flat",
        )  # fmt: skip
        tex = ground_texture(view.grid)
        self.occupancy = scene.add_image(
            f"{ROOT_NODE}/occupancy", tex.image, tex.size_xy_m[0], tex.size_xy_m[1], format="png",
            position=(*tex.center_xy_m, -FLOOR_OFFSET_M), cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        self.robot_path = scene.add_line_segments(
            f"{ROOT_NODE}/robot_path", polyline_segments(decimate_path(view.robot_xyz_map, PATH_STEP_M)),
            palette.ROBOT_RGB, thickness=2.0, thickness_units="screen",
        )  # fmt: skip
        wxyz, xyz = wxyz_position(view.T_map_base[0])
        # without a robot (format v1.1) the frame stays as the cameras' parent but draws no axes
        self.robot = scene.add_frame(f"{ROOT_NODE}/robot", axes_length=0.3, axes_radius=0.015, wxyz=wxyz,
                                     position=xyz, show_axes=view.has_robot)  # fmt: skip
        for role, rgb in (("rear", palette.REAR_CAMERA_RGB), ("front", palette.FRONT_CAMERA_RGB)):
            if role in view.cameras:  # drawn only where the sequence records the camera
                self._add_frustum(scene, f"{ROOT_NODE}/robot/{role}_camera", view.cameras[role], rgb)
        self.person_path = scene.add_line_segments(
            f"{ROOT_NODE}/person_path",
            polyline_segments(decimate_path(view.joints_map[:, ROOT].astype(np.float64), PATH_STEP_M)),
            palette.PERSON_PATH_RGB, thickness=2.0, thickness_units="screen",
        )  # fmt: skip
        self.person = scene.add_frame(f"{ROOT_NODE}/person", show_axes=False)
        self.bones = scene.add_line_segments(
            f"{ROOT_NODE}/person/bones", bone_segments(view.joints_map[0]), palette.PERSON_RGB, thickness=4.0,
            thickness_units="screen",
        )  # fmt: skip
        self.joints = scene.add_point_cloud(
            f"{ROOT_NODE}/person/joints", fill_missing(view.joints_map[0]), palette.PERSON_JOINT_RGB,
            point_size=0.05, point_shape="circle", precision="float32", point_shading="flat",
        )  # fmt: skip
        self.overlay = self._add_forecast_nodes(scene, forecasts)
        self.layers: dict[Layer, viser.SceneNodeHandle] = {
            Layer.CLOUD: self.cloud,
            Layer.OCCUPANCY: self.occupancy,
            Layer.ROBOT_PATH: self.robot_path,
            Layer.ROBOT: self.robot,
            Layer.PERSON_PATH: self.person_path,
            Layer.PERSON: self.person,
        }
        if self.overlay is not None:
            self.layers[Layer.HISTORY] = self.overlay.history
            self.layers[Layer.TRUTH] = self.overlay.truth
        self.plan: PlanNodes | None = None
        if followahead and self.overlay is not None:
            self.plan = self._add_plan_nodes(scene)
            self.layers[Layer.PLAN] = self.plan.group
        self.frame = 0

    @staticmethod
    def _add_frustum(scene: viser.SceneApi, name: str, mount: MountedCamera, rgb: palette.RGB) -> None:
        fov, aspect = frustum_fov_aspect(mount.camera)
        wxyz, xyz = wxyz_position(mount.T_base_optical)
        scene.add_camera_frustum(name, fov, aspect, scale=FRUSTUM_SCALE_M, color=rgb, thickness=2.0,
                                 thickness_units="screen", wxyz=wxyz, position=xyz)  # fmt: skip

    def _add_forecast_nodes(self, scene: viser.SceneApi, forecasts: Forecasts | None) -> ForecastNodes | None:
        if forecasts is None:
            return None
        windows = forecasts.windows_of(self.view.id)
        first = int(windows[0]) if windows.size else 0
        visible = bool(windows.size)

        def add(name: str, segments: NDArrayF32, rgb: palette.RGB) -> viser.LineSegmentsHandle:
            return scene.add_line_segments(f"{ROOT_NODE}/forecast/{name}", segments, rgb, thickness=3.0,
                                           thickness_units="screen", visible=visible)  # fmt: skip

        history, truth, predictions = self.window_segments(first)
        return ForecastNodes(
            history=add("history", history, palette.HISTORY_RGB),
            truth=add("truth", truth, palette.TRUTH_RGB),
            predictions=tuple(add(f"prediction_{k}", seg, palette.prediction_rgb(k))
                              for k, seg in enumerate(predictions)),
        )  # fmt: skip

    @staticmethod
    def _add_plan_nodes(scene: viser.SceneApi) -> PlanNodes:
        empty = np.zeros((0, 2, 3), dtype=np.float32)
        group = scene.add_frame(f"{ROOT_NODE}/followahead", show_axes=False, visible=False)
        plan, executed = (
            scene.add_line_segments(f"{ROOT_NODE}/followahead/{name}", empty, rgb, thickness=3.0,
                                    thickness_units="screen")
            for name, rgb in (("plan", PLAN_RGB), ("executed", EXECUTED_RGB))
        )  # fmt: skip
        return PlanNodes(group=group, plan=plan, executed=executed)

    def show_plan(self, plan: WindowPlan) -> None:
        """Draw a window's follow-ahead plan and the poses the robot drove, as arrows."""
        if self.plan is None:
            return
        self.plan.plan.points = pose_arrows(plan.plan)
        self.plan.executed.points = pose_arrows(plan.executed, length_m=0.2)

    def window_segments(self, window: int) -> tuple[NDArrayF32, NDArrayF32, list[NDArrayF32]]:
        """Segments of one window's overlay: history, true future, and each file's forecast, (S, 2, 3) `map`."""
        fc = self.forecasts
        if fc is None:
            msg = "no forecasts are loaded; pass prediction files to see windows"
            raise ValueError(msg)
        rate = fc.protocol.rate_hz
        hist, fut = fc.history[window], fc.future[window]
        present = hist[-1, ROOT]
        past_frames, future_frames = skeleton_frames(len(hist), rate), skeleton_frames(len(fut), rate)
        return (
            forecast_segments(np.full(3, np.nan), hist, past_frames),
            forecast_segments(present, fut, future_frames),
            [forecast_segments(present, f.joints[window], future_frames) for f in fc.files],
        )

    def show_frame(self, frame: int) -> None:
        """Move the person and the robot to a frame of the timeline (two small messages each)."""
        frame = self.view.timeline.clamp(frame)
        joints = self.view.joints_map[frame]
        self.bones.points = bone_segments(joints)
        self.joints.points = fill_missing(joints)
        wxyz, xyz = wxyz_position(self.view.T_map_base[frame])
        self.robot.wxyz = wxyz
        self.robot.position = xyz
        self.frame = frame

    def show_window(self, window: int) -> None:
        """Draw one window's history, true future and forecasts."""
        if self.overlay is None:
            return
        history, truth, predictions = self.window_segments(window)
        self.overlay.history.points = history
        self.overlay.truth.points = truth
        for handle, seg in zip(self.overlay.predictions, predictions, strict=True):
            handle.points = seg

    def set_color_mode(self, mode: ColorMode) -> None:
        """Colour the cloud by its own colours or by height (computed once, on first use)."""
        if mode is ColorMode.RGB:
            self.cloud.colors = self._rgb
            return
        if self._height_rgb is None:
            self._height_rgb = palette.height_colors(self.view.cloud.points_map[:, 2])
        self.cloud.colors = self._height_rgb

    def person_scene(self, frame: int | None = None) -> np.ndarray:
        """(3,) the person's root at a frame (default the current one) in the browser's coordinates, metres."""
        f = self.frame if frame is None else frame
        return self.view.joints_map[f, ROOT].astype(np.float64) - self.view.origin

    def camera_scene(self, frame: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A camera (position, look-at) on the person at a frame, seen from the robot's side, browser coordinates."""
        f = self.frame if frame is None else frame
        target = self.person_scene(f)
        return viewpoint(target, self.view.T_map_base[f, :3, 3] - self.view.origin), target

    def remove(self) -> None:
        """Remove every node of the sequence (the root takes its children with it)."""
        self.root.remove()

"""The live viewer: inputs checked before any server starts, then the scene, the panel and their wiring.

One timeline is shared by every browser (the frame slider is the single source of truth: playing, stepping
and picking a window all move it); each browser follows the person with its own camera if it wants to.
"""

import functools
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import viser

from realim.benchmark.protocol import load_protocol
from realim.errors import FormatError, ViewerError
from realim.format.keyframes import Camera, read_jpeg
from realim.typing import NDArrayInt
from realim.viewer.followahead import WindowPlan, WindowPlanner, plan_readout
from realim.viewer.forecasts import Forecasts, horizon_table, load_forecasts, rank_windows
from realim.viewer.nodes import WINDOW_LAYERS, ColorMode, Layer, SequenceNodes
from realim.viewer.panel import NO_WINDOW, Jump, Panel, Step, build_panel, info_markdown, parse_sort, window_option
from realim.viewer.server import server_url, start_server, stop_server
from realim.viewer.source import MAX_POINTS, SequenceView, Source, load_view, open_source
from realim.viewer.timeline import parse_speed

__all__ = [
    "PLAY_TICK_S",
    "Inputs",
    "KeyframeGui",
    "ViewerApp",
    "ViewerConfig",
    "assign",
    "check_inputs",
    "open_viewer",
    "run_viewer",
]

PLAY_TICK_S: Final = 1.0 / 30.0  # playback redraws at most this often

KeyframeGui = tuple[viser.GuiFolderHandle, dict[Camera, viser.GuiImageHandle]]


@dataclass(frozen=True)
class ViewerConfig:
    """What `realim view` was asked to show.

    Attributes:
        path: a sequence folder, or a dataset folder (then a sequence picker).
        predictions: prediction files to overlay; they need the dataset (a dataset folder, or a sequence inside
            one).
        split: split the files were made for (name or split file).
        set_name: set of the split the files forecast.
        protocol: protocol name or file.
        sequence: sequence shown first (default: the first the prediction files forecast, else the first).
        host: address to serve on.
        port: port to try first (the next free one is taken if busy).
        max_points: largest cloud sent to browsers (bigger ones keep every k-th point).
        point_size_m: initial point size, metres.
        followahead: a prediction file whose forecasts the follow-ahead DP planner drives on for the selected
            window (drawn as arrows); overlaid like `predictions` (added to them if not among them).
    """

    path: Path
    predictions: tuple[Path, ...] = ()
    split: str = "default"
    set_name: str = "test"
    protocol: str = "realim-v1"
    sequence: str | None = None
    host: str = "127.0.0.1"
    port: int = 8080
    max_points: int = MAX_POINTS
    point_size_m: float = 0.04
    followahead: Path | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            msg = f"port {self.port} is outside 0..65535"
            raise ViewerError(msg)
        if self.max_points < 1 or not self.point_size_m > 0:
            msg = f"max_points ({self.max_points}) and point_size_m ({self.point_size_m}) must be positive"
            raise ViewerError(msg)


@dataclass(frozen=True)
class Inputs:
    """The checked inputs of a viewer."""

    source: Source
    forecasts: Forecasts | None
    first: str
    planner: WindowPlanner | None = None


def check_inputs(config: ViewerConfig) -> Inputs:
    """Resolve and validate everything a viewer needs, before anything is served.

    Raises:
        FormatError: the folder is not a sequence or dataset, the sequence is unknown, or prediction files are
            given for a sequence outside any dataset.
        SubmissionError: a prediction file fails validation against the split's windows.
    """
    source = open_source(config.path)
    if config.sequence is not None and config.sequence not in source.sequences:
        msg = f"{config.path}: no sequence '{config.sequence}' (has {', '.join(source.sequences)}); fix --sequence"
        raise FormatError(msg)
    forecasts, planner = None, None
    paths = list(config.predictions)
    if config.followahead is not None and config.followahead not in paths:
        paths.append(config.followahead)
    if paths:
        if source.dataset is None:
            msg = f"{config.path}: prediction files need the dataset around the sequence; pass the dataset folder"
            raise FormatError(msg)
        forecasts = load_forecasts(source.dataset, paths, split=config.split, set_name=config.set_name,
                                   protocol=load_protocol(config.protocol))  # fmt: skip
        if config.followahead is not None:
            planner = WindowPlanner(source.dataset, forecasts, paths.index(config.followahead))
    # Without --sequence, open on the first sequence that has forecasts to show.
    forecast_ids = [] if forecasts is None else [i for i in forecasts.sequence_ids if i in source.sequences]
    first = config.sequence or (forecast_ids[0] if forecast_ids else next(iter(source.sequences)))
    return Inputs(source=source, forecasts=forecasts, first=first, planner=planner)


def assign(handle: viser.GuiInputHandle[Any], value: object) -> None:
    """Set a panel input for every browser (its update callbacks run, as if a person had changed it)."""
    handle.value = value  # type: ignore[misc]  # viser's setter widens the getter's type; mypy reads it as read-only


class ViewerApp:
    """A running viewer: the server, the scene of the current sequence, the panel and the playback thread."""

    def __init__(self, server: viser.ViserServer, inputs: Inputs, view: SequenceView, config: ViewerConfig) -> None:
        """Build the scene and panel on a started server and start the playback thread."""
        self.server = server
        self.inputs = inputs
        self.config = config
        self.forecasts = inputs.forecasts
        self.planner = inputs.planner
        self.plan: WindowPlan | None = None  # the selected window's follow-ahead plan
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._playing = False
        self._position_s = 0.0
        self._follow: dict[int, viser.GuiCheckboxHandle] = {}
        self._shown_keyframe: dict[Camera, int] = {}
        self._windows: NDArrayInt = np.zeros(0, dtype=np.int64)  # the current sequence's, in list order
        self._window_of_option: dict[str, int] = {}
        self.window: int | None = None
        with server.atomic():
            self.nodes = SequenceNodes(server.scene, view, self.forecasts, point_size_m=config.point_size_m,
                                       followahead=self.planner is not None)  # fmt: skip
            self.panel: Panel = build_panel(server.gui, list(inputs.source.sequences), view, self.forecasts,
                                            point_size_m=config.point_size_m,
                                            followahead=self.planner is not None)  # fmt: skip
            self._keyframe_gui = self._add_keyframe_gui(view)
            self._aim_initial_camera()
            self._wire()
            self._refresh_windows()
            self._show(0)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self._player = threading.Thread(target=self._play_loop, name="realim-view-playback", daemon=True)
        self._player.start()

    @property
    def url(self) -> str:
        """The address browsers open."""
        return server_url(self.server)

    @property
    def view(self) -> SequenceView:
        """The sequence shown."""
        return self.nodes.view

    # --- wiring -------------------------------------------------------------------------------------------

    def _wire(self) -> None:
        p = self.panel
        p.frame.on_update(self._on_frame)
        p.play.on_click(lambda _: self.set_playing(not self._playing))
        p.step.on_click(lambda event: self._on_step(Step(event.target.value)))
        p.point_size.on_update(lambda _: self._locked(self._set_point_size, float(p.point_size.value)))
        p.color_mode.on_update(lambda _: self._locked(self.nodes.set_color_mode, ColorMode(p.color_mode.value)))
        for layer, box in p.layers.items():
            box.on_update(functools.partial(self._on_layer_box, layer))
        p.sequence.on_update(lambda _: self.switch_sequence(p.sequence.value))
        w = p.windows
        if w is None:
            return
        w.sort.on_update(lambda _: self._refresh_windows())
        w.window.on_update(lambda _: self._on_window_option(w.window.value))
        w.jump.on_click(lambda event: self._on_jump(Jump(event.target.value)))
        w.follow_timeline.on_update(lambda _: self._locked(self._show, self.nodes.frame))
        for k, box in enumerate(w.files):
            box.on_update(functools.partial(self._on_prediction_box, k))

    def _locked(self, fn: Callable[..., None], *args: object) -> None:
        with self._lock:
            fn(*args)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        with client.gui.add_folder("This browser"):
            follow = client.gui.add_checkbox("Follow person", initial_value=True,
                                             hint="Keep the camera on the person as the timeline moves")  # fmt: skip
        self._follow[client.client_id] = follow
        with self._lock:
            position, target = self.nodes.camera_scene()
        client.camera.position = position
        client.camera.look_at = target

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        self._follow.pop(client.client_id, None)

    # --- timeline -----------------------------------------------------------------------------------------

    def _on_frame(self, event: viser.GuiEvent[viser.GuiSliderHandle[int]]) -> None:
        with self._lock:
            frame = int(self.panel.frame.value)
            if event.client is not None:  # a person moved the slider: playback continues from there
                self._position_s = self.view.timeline.elapsed(frame)
            self._show(frame)

    def _on_step(self, step: Step) -> None:
        timeline = self.view.timeline
        frame = int(self.panel.frame.value)
        target = {
            Step.BACK_SECOND: timeline.step_seconds(frame, -1.0),
            Step.BACK_FRAME: frame - 1,
            Step.FORWARD_FRAME: frame + 1,
            Step.FORWARD_SECOND: timeline.step_seconds(frame, 1.0),
        }[step]
        self.seek(timeline.clamp(target))

    def seek(self, frame: int) -> None:
        """Move the shared timeline to a frame (every browser follows)."""
        with self._lock:
            frame = self.view.timeline.clamp(frame)
            self._position_s = self.view.timeline.elapsed(frame)
            if frame == self.panel.frame.value:
                self._show(frame)
            else:
                assign(self.panel.frame, frame)  # its callback shows the frame

    def set_playing(self, playing: bool) -> None:
        """Start or pause playback."""
        with self._lock:
            self._playing = playing
            self.panel.play.label = "Pause" if playing else "Play"
            self.panel.play.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def _play_loop(self) -> None:
        last = time.perf_counter()
        while not self._stop.wait(PLAY_TICK_S):
            now = time.perf_counter()
            elapsed, last = now - last, now
            with self._lock:
                if not self._playing:
                    continue
                timeline = self.view.timeline
                speed = parse_speed(self.panel.speed.value)
                self._position_s, ended = timeline.advance(self._position_s, elapsed, speed,
                                                           loop=self.panel.loop.value)  # fmt: skip
                frame = timeline.frame_at(float(timeline.t[0]) + self._position_s)
                if frame != self.panel.frame.value:
                    with self.server.atomic():
                        assign(self.panel.frame, frame)
                if ended:
                    self.set_playing(False)

    def _show(self, frame: int) -> None:
        """Everything that changes with the frame: person, robot, time, cameras, keyframes, followed window."""
        nodes = self.nodes
        nodes.show_frame(frame)
        assign(self.panel.time, self.view.timeline.readout(nodes.frame))
        stamp = float(self.view.timeline.t[nodes.frame])
        self._show_keyframes(stamp)
        w = self.panel.windows
        if w is not None and w.follow_timeline.value and self.forecasts is not None:
            window = self.forecasts.window_at(self.forecasts.windows_of(self.view.id), stamp)
            if window is not None and window != self.window:
                self._select(window, move_timeline=False)
        target = nodes.person_scene()
        for client_id, client in self.server.get_clients().items():
            follow = self._follow.get(client_id)
            if follow is not None and follow.value:
                camera = client.camera
                camera.position = camera.position + (target - camera.look_at)  # moves look_at along with it

    # --- layers and display -------------------------------------------------------------------------------

    def _on_layer_box(self, layer: Layer, event: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
        with self._lock:
            visible = bool(event.target.value)
            needs_window = layer in WINDOW_LAYERS
            self.nodes.layers[layer].visible = visible and (self.window is not None or not needs_window)

    def _set_point_size(self, size_m: float) -> None:
        self.nodes.cloud.point_size = size_m

    def _on_prediction_box(self, k: int, event: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
        with self._lock:
            if self.nodes.overlay is not None:
                self.nodes.overlay.predictions[k].visible = bool(event.target.value) and self.window is not None

    def _add_keyframe_gui(self, view: SequenceView) -> KeyframeGui | None:
        self._shown_keyframe = {}
        if not view.keyframes:
            return None
        gui = self.server.gui
        blank = np.zeros((4, 4, 3), dtype=np.uint8)
        with gui.add_folder("Cameras") as folder:
            images = {cam: gui.add_image(blank, label=f"{cam} camera", format="jpeg")
                      for cam in Camera if cam in view.keyframes}  # fmt: skip
        return folder, images

    def _show_keyframes(self, stamp_s: float) -> None:
        if self._keyframe_gui is None:
            return
        t0 = float(self.view.timeline.t[0])
        for cam, handle in self._keyframe_gui[1].items():
            keys = self.view.keyframes[cam]
            k = keys.nearest(stamp_s)
            if self._shown_keyframe.get(cam) != k:  # images go out only when the nearest keyframe changes
                handle.image = read_jpeg(keys.paths[k])
                handle.label = f"{cam} camera · keyframe at {keys.stamps[k] - t0:.2f} s"
                self._shown_keyframe[cam] = k

    def _aim_initial_camera(self) -> None:
        """New browsers (and viser's "Reset view") start on the person, seen from the robot's side."""
        position, target = self.nodes.camera_scene(0)
        cam = self.server.initial_camera
        cam.look_at = target
        cam.position = position
        cam.up = (0.0, 0.0, 1.0)

    # --- sequences ----------------------------------------------------------------------------------------

    def switch_sequence(self, sequence_id: str) -> None:
        """Show another sequence of the dataset (the panel keeps its settings)."""
        with self._lock:
            if sequence_id == self.view.id:
                return
            self.set_playing(False)
            view = load_view(self.inputs.source.sequences[sequence_id], max_points=self.config.max_points)
            p = self.panel
            with self.server.atomic():
                self.nodes.remove()
                self.nodes = SequenceNodes(self.server.scene, view, self.forecasts,
                                           point_size_m=float(p.point_size.value),
                                           followahead=self.planner is not None)  # fmt: skip
                self.nodes.set_color_mode(ColorMode(p.color_mode.value))
                for layer, box in p.layers.items():
                    self.nodes.layers[layer].visible = box.value
                if self._keyframe_gui is not None:
                    self._keyframe_gui[0].remove()
                self._keyframe_gui = self._add_keyframe_gui(view)
                p.info.content = info_markdown(view)
                p.frame.max = max(view.timeline.frames - 1, 1)
                self.window = None
                self._refresh_windows()
                self._aim_initial_camera()
                self._position_s = 0.0
                if p.frame.value == 0:
                    self._show(0)
                else:
                    assign(p.frame, 0)

    # --- forecast windows ---------------------------------------------------------------------------------

    def _refresh_windows(self) -> None:
        """Refill the window list of the current sequence in the chosen order."""
        w, fc = self.panel.windows, self.forecasts
        if w is None or fc is None:
            return
        with self._lock:
            windows = fc.windows_of(self.view.id)
            ranked_by = parse_sort(fc, w.sort.value)
            if ranked_by is not None:
                errors = fc.files[ranked_by[0]].errors(ranked_by[1])
                if errors is not None:
                    windows = rank_windows(errors, windows, len(fc.labels) - 1)
            self._windows = windows
            t0 = float(self.view.timeline.t[0])
            options = [window_option(fc, int(i), t0, ranked_by) for i in windows]
            self._window_of_option = {}  # the list's own reset to its first entry must not select anything
            w.window.options = options or [NO_WINDOW]
            self._window_of_option = dict(zip(options, windows.tolist(), strict=True))
            if not options:
                self._hide_overlay()
                return
            keep = int(windows[0])
            if self.window is not None and self.window in self._window_of_option.values():
                keep = self.window
            self._select(keep, move_timeline=False)

    def _on_window_option(self, option: str) -> None:
        with self._lock:
            window = self._window_of_option.get(option)
            if window is not None and window != self.window:
                self.select_window(window)

    def _on_jump(self, jump: Jump) -> None:
        with self._lock:
            order = self._windows.tolist()
            if not order:
                return
            at = order.index(self.window) if self.window in order else -1
            target = {Jump.FIRST: 0, Jump.PREVIOUS: max(at - 1, 0), Jump.NEXT: min(at + 1, len(order) - 1)}[jump]
            self.select_window(order[target])

    def select_window(self, window: int) -> None:
        """Show a window's overlay and move the timeline to its present (the last observed frame)."""
        self._select(window, move_timeline=True)

    def _select(self, window: int, *, move_timeline: bool) -> None:
        w, fc = self.panel.windows, self.forecasts
        if w is None or fc is None:
            return
        with self._lock, self.server.atomic():
            self.window = window
            self.nodes.show_window(window)
            overlay = self.nodes.overlay
            if overlay is not None:
                overlay.history.visible = self.panel.layers[Layer.HISTORY].value
                overlay.truth.visible = self.panel.layers[Layer.TRUTH].value
                for handle, box in zip(overlay.predictions, w.files, strict=True):
                    handle.visible = box.value
            self._show_plan(window)
            w.errors.content = f"**{fc.window_ids[window]}**, errors in mm\n\n" + horizon_table(fc, window)
            option = next((o for o, i in self._window_of_option.items() if i == window), None)
            if option is not None and w.window.value != option:
                assign(w.window, option)
            if move_timeline:
                self.seek(self.view.timeline.frame_at(float(fc.present_s[window])))

    def _show_plan(self, window: int) -> None:
        """Plan the window with the follow-ahead planner and draw it (with --followahead)."""
        w, plan_nodes = self.panel.windows, self.nodes.plan
        if self.planner is None or plan_nodes is None or w is None or w.followahead is None:
            return
        self.plan = self.planner.plan(window)
        self.nodes.show_plan(self.plan)
        plan_nodes.group.visible = self.panel.layers[Layer.PLAN].value
        w.followahead.content = plan_readout(self.plan, self.planner)

    def _hide_overlay(self) -> None:
        overlay, w = self.nodes.overlay, self.panel.windows
        self.window = None
        self.plan = None
        if self.nodes.plan is not None:
            self.nodes.plan.group.visible = False
        if overlay is not None:
            for handle in (overlay.history, overlay.truth, *overlay.predictions):
                handle.visible = False
        if w is not None:
            w.errors.content = f"*{self.view.id} has no windows in {self.config.split}/{self.config.set_name}*"

    # --- life cycle ---------------------------------------------------------------------------------------

    def stop(self) -> None:
        """Stop playback and the server; the port is free when this returns (a second call does nothing)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._player.join(timeout=2.0)
        stop_server(self.server)


def open_viewer(config: ViewerConfig) -> ViewerApp:
    """Check the inputs, load the first sequence, start the server and build the scene.

    Raises:
        RealimError: any input problem, before a server is started.
    """
    inputs = check_inputs(config)
    view = load_view(inputs.source.sequences[inputs.first], max_points=config.max_points)
    server = start_server(config.host, config.port)
    try:
        return ViewerApp(server, inputs, view, config)
    except BaseException:
        stop_server(server)
        raise


def run_viewer(config: ViewerConfig, *, echo: Callable[[str], None] = print, poll_s: float = 0.5) -> None:
    """`realim view`: serve until Ctrl-C, then stop cleanly (port freed)."""
    app = open_viewer(config)
    bound = app.server.get_port()
    busy = f" (port {config.port} was busy)" if config.port not in (0, bound) else ""
    echo(f"realim view: {app.view.id} at {app.url}{busy} · Ctrl-C stops")
    if app.forecasts is not None and app.window is None:
        echo(f"realim view: note: {app.view.id} has no windows in {config.split}/{config.set_name}; pick another")
    try:
        while True:
            time.sleep(poll_s)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    echo("realim view: stopped")

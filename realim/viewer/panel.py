"""The control panel: the GUI elements of the viewer, built once; `app.py` wires their callbacks."""

from dataclasses import dataclass
from enum import StrEnum, unique

import numpy as np
import viser

from realim import palette
from realim.viewer.forecasts import Forecasts, Metric
from realim.viewer.nodes import WINDOW_LAYERS, ColorMode, Layer
from realim.viewer.source import SequenceView
from realim.viewer.timeline import SPEEDS

__all__ = [
    "NO_WINDOW",
    "Jump",
    "Panel",
    "Step",
    "WindowPanel",
    "build_panel",
    "info_markdown",
    "parse_sort",
    "sort_options",
    "window_option",
]

NO_WINDOW = "(no windows of the set in this sequence)"


@unique
class Step(StrEnum):
    """The timeline's step buttons."""

    BACK_SECOND = "-1 s"
    BACK_FRAME = "-1"
    FORWARD_FRAME = "+1"
    FORWARD_SECOND = "+1 s"


@unique
class Jump(StrEnum):
    """Moves through the sorted window list."""

    FIRST = "first"
    PREVIOUS = "prev"
    NEXT = "next"


@dataclass(frozen=True)
class WindowPanel:
    """GUI of the forecast overlay."""

    sort: viser.GuiDropdownHandle[str]
    window: viser.GuiDropdownHandle[str]
    jump: viser.GuiButtonGroupHandle
    follow_timeline: viser.GuiCheckboxHandle
    files: tuple[viser.GuiCheckboxHandle, ...]
    errors: viser.GuiMarkdownHandle
    followahead: viser.GuiMarkdownHandle | None  # the follow-ahead plan's readout (with --followahead)


@dataclass(frozen=True)
class Panel:
    """Every shared GUI element (per-browser ones are added per client by the app)."""

    sequence: viser.GuiDropdownHandle[str]
    info: viser.GuiMarkdownHandle
    frame: viser.GuiSliderHandle[int]
    time: viser.GuiTextHandle
    play: viser.GuiButtonHandle
    step: viser.GuiButtonGroupHandle
    speed: viser.GuiDropdownHandle[str]
    loop: viser.GuiCheckboxHandle
    point_size: viser.GuiSliderHandle[float]
    color_mode: viser.GuiDropdownHandle[str]
    layers: dict[Layer, viser.GuiCheckboxHandle]
    windows: WindowPanel | None


def sort_options(forecasts: Forecasts) -> list[str]:
    """The window list's orderings: by time, or worst first by each file's path or pose error (last horizon)."""
    last = forecasts.labels[-1]
    options = ["time"]
    for f in forecasts.files:
        options += [f"worst {m} {last}: {f.label}" for m in Metric if f.errors(m) is not None]
    return options


def parse_sort(forecasts: Forecasts, option: str) -> tuple[int, Metric] | None:
    """(file index, metric) of a sort option, None for time order."""
    for k, f in enumerate(forecasts.files):
        for m in Metric:
            if option.startswith(f"worst {m} ") and option.endswith(f": {f.label}"):
                return k, m
    return None


def window_option(forecasts: Forecasts, window: int, t0_s: float, ranked_by: tuple[int, Metric] | None) -> str:
    """A window's line in the list: id, time of its present, and the ranking error."""
    text = f"{forecasts.window_ids[window]} @ {forecasts.present_s[window] - t0_s:.1f} s"
    if ranked_by is not None:
        k, m = ranked_by
        errors = forecasts.files[k].errors(m)
        value = np.nan if errors is None else errors[window, -1]
        text += f" · {m} {value:.0f} mm" if np.isfinite(value) else f" · {m} n/a"
    return text


def info_markdown(view: SequenceView) -> str:
    """The sequence summary shown under the picker."""
    cloud = f"{view.cloud.points_map.shape[0]:,} points"
    if view.cloud_stride > 1:
        cloud += f" (every {view.cloud_stride}th of {view.cloud_total:,})"
    cams = "" if view.cameras else " (no camera calibration recorded: no frustums)"
    x0, x1, y0, y1 = view.grid.extent_m
    return (
        f"**{view.id}** · rig `{view.rig}`{cams}  \n"
        f"{view.timeline.duration_s:.1f} s, {view.timeline.frames} frames · {cloud}  \n"
        f"map {x1 - x0:.1f} x {y1 - y0:.1f} m · scene origin = map ({view.origin[0]:.2f}, {view.origin[1]:.2f}) m"
    )


def build_panel(gui: viser.GuiApi, sequence_ids: list[str], view: SequenceView, forecasts: Forecasts | None,
                *, point_size_m: float, followahead: bool = False) -> Panel:  # fmt: skip
    """Add the panel's elements for a first sequence.

    Args:
        gui: the server's GUI.
        sequence_ids: every sequence that can be picked.
        view: the sequence shown first.
        forecasts: loaded prediction files and windows, or None.
        point_size_m: initial cloud point size, metres.
        followahead: add the follow-ahead plan's layer and readout (with forecasts only).
    """
    with gui.add_folder("Recording"):
        sequence = gui.add_dropdown("Sequence", sequence_ids, initial_value=view.id,
                                    disabled=len(sequence_ids) < 2)  # fmt: skip
        info = gui.add_markdown(info_markdown(view))
    with gui.add_folder("Timeline"):
        frame = gui.add_slider("Frame", min=0, max=max(view.timeline.frames - 1, 1), step=1, initial_value=0)
        time = gui.add_text("Time", initial_value=view.timeline.readout(0), disabled=True)
        play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
        step = gui.add_button_group("Step", [s.value for s in Step])
        speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
        loop = gui.add_checkbox("Loop", initial_value=True)
    with gui.add_folder("Display"):
        point_size = gui.add_slider("Point size (m)", min=0.005, max=0.2, step=0.005, initial_value=point_size_m)
        color_mode = gui.add_dropdown("Colour by", [c.value for c in ColorMode], initial_value=ColorMode.RGB.value)
    with gui.add_folder("Layers"):
        drawn = {Layer.HISTORY, Layer.TRUTH} if forecasts is not None else set()
        drawn |= {Layer.PLAN} if followahead and forecasts is not None else set()
        shown = [layer for layer in Layer if layer in drawn or layer not in WINDOW_LAYERS]
        layers = {layer: gui.add_checkbox(layer.value, initial_value=True) for layer in shown}
    windows = None if forecasts is None else _window_panel(gui, forecasts, followahead=followahead)
    return Panel(sequence, info, frame, time, play, step, speed, loop, point_size, color_mode, layers, windows)


def _window_panel(gui: viser.GuiApi, forecasts: Forecasts, *, followahead: bool) -> WindowPanel:
    with gui.add_folder("Forecasts"):
        legend = "history **green** · truth **blue** · " + " · ".join(
            f"{f.label} **{palette.prediction_name(k)}**" for k, f in enumerate(forecasts.files)
        )
        gui.add_markdown(legend if forecasts.files else "history **green** · truth **blue** (no prediction files)")
        sort = gui.add_dropdown("Sort by", sort_options(forecasts))
        window = gui.add_dropdown("Window", [NO_WINDOW])
        jump = gui.add_button_group("Go to", [j.value for j in Jump])
        follow = gui.add_checkbox(
            "Follow timeline", initial_value=False, hint="Show the window whose present is the latest before the frame"
        )
        files = tuple(gui.add_checkbox(f.label, initial_value=True) for f in forecasts.files)
        errors = gui.add_markdown("")
        plan = gui.add_markdown("") if followahead else None
    return WindowPanel(sort, window, jump, follow, files, errors, plan)

"""Static export: a sequence's scene and its timeline recorded into a file that plays without a server.

viser 1.1 serializes a scene with `ViserServer.get_scene_serializer()`: every scene message, with
`insert_sleep` between frames, becomes a recording that viser's own client plays back (play/pause, a time
scrubber, speed). `.html` embeds the recording and the client in one page that opens from disk (file://);
`.viser` is the bare recording, for viser's player page (`?playbackPath=`, served over HTTP). GUI elements are
not recorded: an export has the scene and its playback bar, not realim's panel.
"""

from pathlib import Path
from typing import Final

import numpy as np
from tqdm import tqdm

from realim.errors import ViewerError
from realim.format.skeleton import ROOT
from realim.io import atomic_file, refuse_existing
from realim.typing import NDArrayF64
from realim.viewer.app import ViewerConfig, check_inputs
from realim.viewer.nodes import SequenceNodes
from realim.viewer.server import start_server, stop_server
from realim.viewer.source import load_view

__all__ = ["EXPORT_RATE_HZ", "SUFFIXES", "export_scene", "overview_camera"]

EXPORT_RATE_HZ: Final = 10.0
SUFFIXES: Final = (".html", ".viser")


def overview_camera(root_xy_m: NDArrayF64) -> tuple[NDArrayF64, NDArrayF64]:
    """A camera that sees the whole walk from above and to the south, looking at its middle.

    Args:
        root_xy_m: (N, 2) the person's root on the floor, in the scene's coordinates, metres.

    Returns:
        (3,) position and (3,) look-at point, metres.
    """
    lo, hi = root_xy_m.min(axis=0), root_xy_m.max(axis=0)
    centre = np.array([*(0.5 * (lo + hi)), 0.0])
    extent = max(float(np.max(hi - lo)), 4.0)
    return centre + np.array([0.0, -0.6 * extent, 0.8 * extent]), centre


def export_scene(config: ViewerConfig, out: Path, *, rate_hz: float = EXPORT_RATE_HZ, progress: bool = True) -> int:
    """Record the first sequence of a viewer's inputs into a static file.

    The person, the robot and (with prediction files) the forecast of the window whose present was the latest
    are recorded `rate_hz` times a second of the sequence.

    Args:
        config: what to show (the server settings are ignored: a private server on 127.0.0.1 records).
        out: the .html or .viser file to write (never overwritten).
        rate_hz: recorded frames per second of sequence time.
        progress: show a progress bar.

    Returns:
        Bytes written.

    Raises:
        ViewerError: `out` has another suffix.
        OutputExistsError: `out` exists already.
        RealimError: the inputs are invalid (checked before anything is recorded).
    """
    if out.suffix.lower() not in SUFFIXES:
        msg = f"{out}: export to a .html file (opens from disk) or a .viser recording"
        raise ViewerError(msg)
    refuse_existing(out)
    inputs = check_inputs(config)
    view = load_view(inputs.source.sequences[inputs.first], max_points=config.max_points)
    server = start_server("127.0.0.1", 0)
    try:
        nodes = SequenceNodes(server.scene, view, inputs.forecasts, point_size_m=config.point_size_m)
        position, look_at = overview_camera(view.joints_map[:, ROOT, :2].astype(np.float64) - view.origin[:2])
        server.initial_camera.look_at = look_at
        server.initial_camera.position = position
        server.initial_camera.up = (0.0, 0.0, 1.0)
        fc = inputs.forecasts
        windows = fc.windows_of(view.id) if fc is not None else np.zeros(0, dtype=np.int64)
        if nodes.overlay is not None and windows.size == 0:
            for handle in (nodes.overlay.history, nodes.overlay.truth, *nodes.overlay.predictions):
                handle.visible = False
        recorder = server.get_scene_serializer()
        timeline = view.timeline
        stamps = float(timeline.t[0]) + np.arange(0.0, timeline.duration_s + 1e-9, 1.0 / rate_hz)
        shown: int | None = None
        for stamp in tqdm(stamps, desc="export", unit="frame", disable=not progress, dynamic_ncols=True):
            with server.atomic():
                nodes.show_frame(timeline.frame_at(float(stamp)))
                window = fc.window_at(windows, float(stamp)) if fc is not None else None
                if window is not None and window != shown:
                    nodes.show_window(window)
                    shown = window
            recorder.insert_sleep(1.0 / rate_hz)
        data = recorder.as_html() if out.suffix.lower() == ".html" else recorder.serialize()
    finally:
        stop_server(server)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    with atomic_file(out) as tmp:
        tmp.write_bytes(payload)
    return len(payload)

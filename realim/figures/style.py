"""The house style of the static figures: the viewer's palette, paper column widths, fixed fonts, exact bytes.

Every figure is drawn with matplotlib's object API (`Figure`, no pyplot state, no display) inside `figure_style()`,
and written by `save_figure`, which picks the format by suffix (SVG, PDF or PNG) and writes it aside, then renames
it into place. The same input gives the same bytes: SVG ids come from a fixed salt, no format carries a date, text
is set in DejaVu Sans (shipped with matplotlib, so every machine has the same font) and PDFs embed it as TrueType.
"""

import contextlib
from collections.abc import Iterator
from enum import StrEnum, unique
from pathlib import Path
from typing import Any, Final

import matplotlib as mpl
from matplotlib.figure import Figure
from matplotlib.typing import RcKeyType

from realim import __version__
from realim.errors import RealimError
from realim.io import atomic_file
from realim.palette import (
    FREE_SHADE,
    HISTORY_RGB,
    OCCUPIED_SHADE,
    REAR_CAMERA_RGB,
    RGB,
    ROBOT_RGB,
    TRUTH_RGB,
    UNKNOWN_SHADE,
    prediction_rgb,
)

__all__ = [
    "CAMERA",
    "FORMATS",
    "FREE",
    "HISTORY",
    "MARKERS",
    "OCCUPIED",
    "PNG_DPI",
    "RC",
    "ROBOT",
    "TRUTH",
    "UNKNOWN",
    "FigureError",
    "Width",
    "check_output",
    "figure_style",
    "method_color",
    "new_figure",
    "save_figure",
    "to_float",
]

ColorF = tuple[float, float, float]


class FigureError(RealimError):
    """A figure was asked of input it cannot draw (unknown window, mismatched file, unsupported format)."""


def to_float(rgb: RGB) -> ColorF:
    """An 8-bit RGB triple as matplotlib's 0-1 floats."""
    return (rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0)


def _grey(shade: int) -> ColorF:
    return to_float((shade, shade, shade))


# The paper's colours, as the viewer draws them: history green, prediction red (one shade per file), truth blue.
HISTORY: Final = to_float(HISTORY_RGB)
TRUTH: Final = to_float(TRUTH_RGB)
ROBOT: Final = to_float(ROBOT_RGB)
CAMERA: Final = to_float(REAR_CAMERA_RGB)
FREE: Final = _grey(FREE_SHADE)
OCCUPIED: Final = _grey(OCCUPIED_SHADE)
UNKNOWN: Final = _grey(UNKNOWN_SHADE)
# Markers per method, so curves stay apart in greyscale print too.
MARKERS: Final = ("o", "s", "^", "D", "v")


def method_color(k: int) -> ColorF:
    """Colour of the k-th prediction file or method (0-based), the viewer's order."""
    return to_float(prediction_rgb(k))


@unique
class Width(StrEnum):
    """Figure widths of a two-column paper (IEEE: 3.5 in and 7.16 in)."""

    ONE = "one"
    TWO = "two"

    @property
    def inches(self) -> float:
        """The width in inches."""
        return 3.5 if self is Width.ONE else 7.16


FORMATS: Final = (".svg", ".pdf", ".png")
PNG_DPI: Final = 300

RC: Final[dict[RcKeyType, Any]] = {
    "font.family": "DejaVu Sans",
    "font.size": 7.0,
    "axes.titlesize": 7.5,
    "axes.labelsize": 7.0,
    "xtick.labelsize": 6.5,
    "ytick.labelsize": 6.5,
    "legend.fontsize": 6.5,
    "legend.frameon": False,
    "axes.linewidth": 0.6,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "lines.linewidth": 1.2,
    "lines.markersize": 3.0,
    "grid.linewidth": 0.4,
    "grid.alpha": 0.4,
    "image.interpolation": "nearest",
    "svg.hashsalt": "realim",  # fixed ids: the same figure gives the same SVG bytes
    "svg.fonttype": "path",  # glyphs as outlines: the SVG looks the same without the font installed
    "pdf.fonttype": 42,  # TrueType embedded (journals refuse Type 3 fonts)
    "ps.fonttype": 42,
    "savefig.dpi": PNG_DPI,  # also the resolution of map images inside SVG and PDF
    "savefig.bbox": None,  # the size asked for is the size written
}


@contextlib.contextmanager
def figure_style() -> Iterator[None]:
    """matplotlib settings of every figure (`RC`), from drawing to saving; the caller's settings are restored."""
    with mpl.rc_context(RC):
        yield


def new_figure(width: Width, height_in: float) -> Figure:
    """A figure of a paper's column width, laid out by matplotlib's constrained layout (call in `figure_style`)."""
    return Figure(figsize=(width.inches, height_in), layout="constrained")


def _metadata(suffix: str) -> dict[str, Any]:
    """Metadata without dates (the bytes depend only on the figure) and with the program that drew it."""
    creator = f"realim {__version__} (matplotlib {mpl.__version__})"
    if suffix == ".svg":
        return {"Date": None, "Creator": creator}
    if suffix == ".pdf":
        return {"CreationDate": None, "ModDate": None, "Creator": creator, "Producer": creator}
    return {"Software": creator}


def check_output(out: Path) -> str:
    """The format of an output path, from its suffix.

    Raises:
        FigureError: the suffix is not .svg, .pdf or .png.
    """
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        msg = f"{out}: figures are written as {', '.join(FORMATS)} (SVG and PDF are vector); give one of those"
        raise FigureError(msg)
    return suffix


def save_figure(fig: Figure, out: Path) -> int:
    """Write a figure to `out` (format by suffix), aside and then renamed into place.

    Returns:
        The file's size in bytes.

    Raises:
        FigureError: unsupported suffix.
        OutputExistsError: `out` exists already (figures are never overwritten).
    """
    suffix = check_output(out)
    with figure_style(), atomic_file(out) as tmp:
        fig.savefig(tmp, format=suffix[1:], metadata=_metadata(suffix))
    return out.stat().st_size

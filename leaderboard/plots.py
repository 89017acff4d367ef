"""The submission page's figure: path and pose error against horizon, beside the hosted baselines' (SVG).

Drawn with matplotlib's object API (no pyplot state), so concurrent requests never share a figure.
"""

import io
from dataclasses import dataclass

from matplotlib.backends.backend_svg import FigureCanvasSVG
from matplotlib.figure import Figure

from realim.benchmark.protocol import Protocol

__all__ = ["Series", "error_plot", "horizon_seconds"]


@dataclass(frozen=True)
class Series:
    """One method's errors per horizon label, mm (None where missing)."""

    name: str
    path_mm: dict[str, float | None]
    pose_mm: dict[str, float | None] | None
    highlight: bool = False


def horizon_seconds(protocol: Protocol) -> dict[str, float]:
    """Each horizon's time ahead, seconds (the mean time of its future frames)."""
    return {h.label: (sum(h.frames) / len(h.frames) + 1.0) / protocol.rate_hz for h in protocol.horizons}


def error_plot(protocol: Protocol, series: list[Series]) -> str:
    """Path and pose error against horizon as an SVG document (text)."""
    seconds = horizon_seconds(protocol)
    fig = Figure(figsize=(8.0, 3.2), layout="constrained")
    FigureCanvasSVG(fig)
    for ax, key, title in zip(fig.subplots(1, 2), ("path_mm", "pose_mm"), ("path error", "pose error"),
                              strict=True):  # fmt: skip
        for s in series:
            values = s.path_mm if key == "path_mm" else s.pose_mm
            if values is None:
                continue
            pts = [(t, values.get(lab)) for lab, t in seconds.items()]
            xs = [t for t, v in pts if v is not None]
            ys = [v for _, v in pts if v is not None]
            ax.plot(xs, ys, marker="o", linewidth=2.5 if s.highlight else 1.2, linestyle="-" if s.highlight else "--",
                    label=s.name, zorder=3 if s.highlight else 2)  # fmt: skip
        ax.set_title(f"{title} (lower is better)", fontsize=10)
        ax.set_xlabel("horizon (s)")
        ax.set_ylabel("mm")
        ax.grid(alpha=0.3)
        if ax.has_data():
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "n/a (path-only)", ha="center", va="center", transform=ax.transAxes)
    buf = io.StringIO()
    fig.savefig(buf, format="svg")
    return buf.getvalue()

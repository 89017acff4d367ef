"""`realim plot errors`: path and pose error against horizon, one line per method, from `realim score --json` records.

A horizon sits at its mean time ahead (realim-v1's 1.5 s is the mean of 1.4 s and 1.6 s; the paper protocol's
is 1.7 s); the means over 2 s and 3 s are not points in time and are left out. The 95 % intervals the record
carries (`ci95`) are drawn as bands; a record without them, or a horizon without one, gets the line alone.
`per_building=True` draws small multiples, one row per building, from the records' per-building errors (which
carry no intervals).
"""

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from matplotlib.axes import Axes
from matplotlib.figure import Figure

from realim.benchmark.protocol import Protocol, load_protocol
from realim.errors import RealimError
from realim.figures.style import MARKERS, FigureError, Width, figure_style, method_color, new_figure

__all__ = ["METRICS", "ErrorSeries", "ScoreCurves", "error_figure", "horizon_seconds", "load_records"]

METRICS: Final = (("path_mm", "path error (mm)"), ("pose_mm", "pose error (mm)"))


@dataclass(frozen=True)
class ErrorSeries:
    """One method's errors at each horizon, mm, with their 95 % intervals where the record has them.

    Attributes:
        values: metric ("path_mm", "pose_mm") -> horizon label -> mm (None where n/a); a missing metric is n/a.
        bands: metric -> horizon label -> (low, high) mm.
    """

    values: dict[str, dict[str, float | None]]
    bands: dict[str, dict[str, tuple[float, float]]]


@dataclass(frozen=True)
class ScoreCurves:
    """The records of one figure, checked to share a protocol.

    Attributes:
        protocol: the protocol the records were scored under.
        methods: legend label of each record, in the order given.
        overall: each record's errors over the whole scored set.
        buildings: building -> each record's errors there (None where that record has no such building).
    """

    protocol: Protocol
    methods: tuple[str, ...]
    overall: tuple[ErrorSeries, ...]
    buildings: dict[str, tuple[ErrorSeries | None, ...]]


def horizon_seconds(protocol: Protocol) -> dict[str, float]:
    """Each horizon's mean time ahead, seconds (future frame k lies (k + 1) / rate seconds ahead)."""
    return {h.label: (sum(h.frames) / len(h.frames) + 1.0) / protocol.rate_hz for h in protocol.horizons}


def _number(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _values(doc: dict[str, Any]) -> dict[str, dict[str, float | None]]:
    out = {}
    for key, _ in METRICS:
        table = doc.get(key)
        if isinstance(table, dict):
            out[key] = {str(label): _number(v) for label, v in table.items()}
    return out


def _bands(record: dict[str, Any]) -> dict[str, dict[str, tuple[float, float]]]:
    """The record's 95 % intervals as it stores them (label -> [low, high]); anything else is no band."""
    ci = record.get("ci95")
    out: dict[str, dict[str, tuple[float, float]]] = {}
    if not isinstance(ci, dict):
        return out
    for key, _ in METRICS:
        table = ci.get(key)
        if not isinstance(table, dict):
            continue
        for label, pair in table.items():
            if isinstance(pair, list | tuple) and len(pair) == 2:
                lo, hi = _number(pair[0]), _number(pair[1])
                if lo is not None and hi is not None:
                    out.setdefault(key, {})[str(label)] = (lo, hi)
    return out


def _read(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        msg = f"{path}: not JSON ({err.msg} at line {err.lineno}); give records written by `realim score --json`"
        raise FigureError(msg) from err
    if not (isinstance(doc, dict) and isinstance(doc.get("protocol"), str) and isinstance(doc.get("path_mm"), dict)):
        msg = f"{path}: not a score record (no 'protocol', 'path_mm'); give records written by `realim score --json`"
        raise FigureError(msg)
    return doc


def _protocol(records: list[dict[str, Any]], paths: list[Path], protocol: Protocol | None) -> Protocol:
    """The records' common protocol (by name, and by the protocol file's sha256 where a record carries it).

    Raises:
        FigureError: a record names another protocol than the first, or than `protocol`.
    """
    first = records[0]
    for path, record in zip(paths, records, strict=True):
        same_sha = record.get("protocol_sha256") in (None, first.get("protocol_sha256"))
        if record["protocol"] != first["protocol"] or not same_sha:
            msg = (f"{path}: scored under protocol '{record['protocol']}', {paths[0]} under '{first['protocol']}'"
                   f"{'' if record['protocol'] != first['protocol'] else ' (another version of its file)'}; "
                   "plot records of one protocol together")  # fmt: skip
            raise FigureError(msg)
    if protocol is None:
        try:
            protocol = load_protocol(first["protocol"])
        except RealimError as err:
            msg = f"{paths[0]}: protocol '{first['protocol']}' is not built in; pass its file with --protocol ({err})"
            raise FigureError(msg) from err
    if protocol.name != first["protocol"]:
        msg = f"{paths[0]}: scored under protocol '{first['protocol']}', not the '{protocol.name}' given"
        raise FigureError(msg)
    return protocol


def load_records(paths: list[Path], protocol: Protocol | None = None) -> ScoreCurves:
    """Read score records (`realim score --json`) for one figure.

    Args:
        paths: the records, one per method, in legend order.
        protocol: the protocol they were scored under; default the built-in one they name.

    Raises:
        FigureError: a file that is not a score record, records of different protocols, or an unknown protocol.
        OSError: a file cannot be read.
    """
    if not paths:
        msg = "give at least one score record (`realim score --json`)"
        raise FigureError(msg)
    records = [_read(p) for p in paths]
    protocol = _protocol(records, paths, protocol)
    methods = [str(r.get("method") or p.stem) for r, p in zip(records, paths, strict=True)]
    counts = Counter(methods)
    methods = [m if counts[m] == 1 else f"{m} ({p.name})" for m, p in zip(methods, paths, strict=True)]
    overall = tuple(ErrorSeries(values=_values(r), bands=_bands(r)) for r in records)
    names = sorted({str(b) for r in records if isinstance(r.get("per_building"), dict) for b in r["per_building"]})
    buildings = {b: tuple(ErrorSeries(values=_values(r["per_building"][b]), bands={})
                          if isinstance(r.get("per_building"), dict) and isinstance(r["per_building"].get(b), dict)
                          else None for r in records) for b in names}  # fmt: skip
    return ScoreCurves(protocol=protocol, methods=tuple(methods), overall=overall, buildings=buildings)


def _draw(ax: Axes, curves: ScoreCurves, series: tuple[ErrorSeries | None, ...], key: str) -> None:
    seconds = horizon_seconds(curves.protocol)
    for k, (label, s) in enumerate(zip(curves.methods, series, strict=True)):
        table = {} if s is None else s.values.get(key) or {}
        pts = [(t, table.get(lab)) for lab, t in seconds.items()]
        xs = [t for t, v in pts if v is not None]
        ys = [v for _, v in pts if v is not None]
        if not xs:
            continue
        color = method_color(k)
        ax.plot(xs, ys, color=color, marker=MARKERS[k % len(MARKERS)], label=label, zorder=3)
        band = {} if s is None else s.bands.get(key, {})
        pairs = [(t, band[lab]) for lab, t in seconds.items() if lab in band]
        if pairs:
            ax.fill_between([t for t, _ in pairs], [b[0] for _, b in pairs], [b[1] for _, b in pairs],
                            color=color, alpha=0.2, linewidth=0, zorder=2)  # fmt: skip
    ax.set_xlim(0.0, max(seconds.values(), default=1.0) * 1.05)
    ax.set_ylim(bottom=0.0)
    ax.grid(True)
    if not ax.has_data():
        ax.text(0.5, 0.5, "n/a (path only)", ha="center", va="center", transform=ax.transAxes)


def error_figure(curves: ScoreCurves, *, per_building: bool = False, width: Width = Width.TWO) -> Figure:
    """Path and pose error against horizon; with `per_building`, one row of the two per building.

    The pose column is left out when no record has pose errors (path-only data or forecasts).
    """
    keys = [(k, t) for k, t in METRICS if any(s.values.get(k) for s in curves.overall)]
    keys = keys or list(METRICS[:1])
    rows = [("", curves.overall)] if not per_building else list(curves.buildings.items())
    if not rows:
        msg = "the records hold no per-building errors; plot them without --per-building"
        raise FigureError(msg)
    panel_in = min(2.2, width.inches / len(keys) * 0.62)
    with figure_style():
        fig = new_figure(width, len(rows) * panel_in + 0.35)
        axes = fig.subplots(len(rows), len(keys), squeeze=False, sharex=True)
        for r, (building, series) in enumerate(rows):
            for c, (key, title) in enumerate(keys):
                ax = axes[r][c]
                _draw(ax, curves, series, key)
                ax.set_ylabel(title)
                if building:
                    ax.set_title(f"building {building}")
                if r == len(rows) - 1:
                    ax.set_xlabel("horizon (s)")
        handles, labels = [], []
        for ax in axes.flat:
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 5))
    return fig

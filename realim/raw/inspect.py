"""`realim inspect`: what a ROS bag, rosbag2 folder, MCAP file or rtabmap database holds.

Bags: per topic its type, message count, header-stamp span, median rate, gaps (seq gaps where ROS 1 headers
carry them, and stamp steps over 1.5 median periods) and stamps out of receive order. Databases: schema
version (and whether realim reads it), nodes, links by type, the first node's calibration, depth encoding,
optimised poses and map, and the rtabmap parameters of the last session.
"""

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from realim.raw.bags import Recording, classify
from realim.raw.rtabmap.reader import RtabmapDatabase
from realim.raw.rtabmap.writer import LinkType

__all__ = ["format_inspection", "inspect_bag", "inspect_database", "inspect_path"]


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size


def inspect_bag(path: Path, *, tolerant: bool = False) -> dict[str, Any]:
    """Summary of one bag, rosbag2 folder or MCAP file (reads every message's header, decodes none).

    Raises:
        ConvertError: the file cannot be read (unindexed without `tolerant`, damaged, not a recording).
    """
    stamps: dict[str, list[int]] = defaultdict(list)
    seqs: dict[str, list[int]] = defaultdict(list)
    with Recording([path], tolerant=tolerant) as rec:
        first_bag: int | None = None
        last_bag = 0
        for m in rec.messages(rec.topics):
            stamps[m.topic].append(m.stamp_ns)
            seqs[m.topic].append(m.seq)
            first_bag = m.bag_ns if first_bag is None else first_bag
            last_bag = m.bag_ns
        topics = {}
        for name, info in sorted(rec.topics.items()):
            s = np.array(stamps.get(name, []), dtype=np.int64)
            q = np.array(seqs.get(name, []), dtype=np.int64)
            dt = np.diff(np.sort(s)).astype(np.float64) * 1e-9
            period = float(np.median(dt)) if dt.size else 0.0
            entry: dict[str, Any] = {"type": info.msgtype, "messages": int(s.size)}
            if s.size:
                entry |= {"first_stamp": round(s.min() * 1e-9, 6), "last_stamp": round(s.max() * 1e-9, 6)}
            if period > 0:
                entry |= {
                    "rate_hz": round(1.0 / period, 3),
                    "stamp_gaps": int((dt > 1.5 * period).sum()),
                    "largest_gap_s": round(float(dt.max()), 4),
                }
            if q.size > 1 and (q >= 0).all() and q.any():
                steps = np.diff(q)
                entry["seq_gaps"] = int(steps[steps > 1].sum() - (steps > 1).sum())
            entry["stamps_out_of_receive_order"] = int((np.diff(s) < 0).sum()) if s.size > 1 else 0
            topics[name] = entry
        return {
            "file": str(path),
            "kind": rec.kind.value,
            "bytes": _size(path),
            "messages": int(sum(len(v) for v in stamps.values())),
            "start": round(first_bag * 1e-9, 6) if first_bag is not None else None,
            "duration_s": round((last_bag - first_bag) * 1e-9, 3) if first_bag is not None else 0.0,
            "tolerant_scan": tolerant,
            "warnings": list(rec.warnings),
            "topics": topics,
        }


def inspect_database(path: Path) -> dict[str, Any]:
    """Summary of an rtabmap database (opened read-only).

    Raises:
        ConvertError: not an rtabmap database, or a schema realim does not read (the message names it).
    """
    with RtabmapDatabase(path) as db:
        nodes = db.nodes()
        links = db.links()
        kinds, counts = np.unique(links.types, return_counts=True)
        names = {int(t): t.name.lower() for t in LinkType}
        opt = db.optimized_poses()
        grid = db.optimized_map()
        models = db.first_calibration()
        calibration = [
            {
                "width": c.width,
                "height": c.height,
                "fx": round(float(c.K[0, 0]), 3),
                "fy": round(float(c.K[1, 1]), 3),
                "cx": round(float(c.K[0, 2]), 3),
                "cy": round(float(c.K[1, 2]), 3),
                "distortion": [round(float(v), 6) for v in c.D],
                "local_xyz_m": [round(float(v), 4) for v in c.T_base_optical[:3, 3]],
            }
            for c in models
        ]
        params = db.parameters
        return {
            "file": str(path),
            "kind": "rtabmap",
            "bytes": path.stat().st_size,
            "version": db.version_text,
            "nodes": db.count("Node"),
            "nodes_with_pose": int(nodes.ids.size),
            "map_ids": sorted({int(v) for v in nodes.map_ids}),
            "intermediate_nodes": int((nodes.weights == -1).sum()),
            "stamps": [round(float(nodes.stamp_s.min()), 6), round(float(nodes.stamp_s.max()), 6)]
            if nodes.ids.size
            else [],
            "links": {names.get(int(k), str(int(k))): int(c) for k, c in zip(kinds, counts, strict=True)},
            "calibration": calibration,
            "depth_format": db.depth_format(),
            "optimised_poses": int(opt[0].size) if opt is not None else 0,
            "optimised_map": {
                "width": grid.shape[1],
                "height": grid.shape[0],
                "resolution_m": grid.resolution_m,
                "occupied_cells": int(grid.occupied.sum()),
                "free_cells": int(grid.free.sum()),
            }
            if grid is not None
            else None,
            "sessions": db.count("Info"),
            "parameters": params,
            "warnings": list(db.warnings),
        }


def inspect_path(path: Path, *, tolerant: bool = False) -> dict[str, Any]:
    """Summary of a bag, rosbag2 folder, MCAP file or rtabmap database (told apart by content and suffix).

    Raises:
        ConvertError: the path is none of those or cannot be read.
    """
    if path.is_file():
        with path.open("rb") as f:
            head = f.read(16)
        if head.startswith(b"SQLite format 3"):
            return inspect_database(path)
    classify(path)
    return inspect_bag(path, tolerant=tolerant)


def format_inspection(summary: dict[str, Any]) -> str:
    """The summary as text: a header line, then a table of topics or a list of database facts."""
    lines = [f"{summary['file']}  ({summary['kind']}, {summary['bytes'] / 1e6:.1f} MB)"]
    if summary["kind"] == "rtabmap":
        keys = (
            "version",
            "nodes",
            "nodes_with_pose",
            "map_ids",
            "intermediate_nodes",
            "stamps",
            "links",
            "calibration",
            "depth_format",
            "optimised_poses",
            "optimised_map",
            "sessions",
        )
        lines += [f"  {k}: {summary[k]}" for k in keys]
        grid = [f"{k}={v}" for k, v in summary["parameters"].items() if k.startswith(("Grid/", "Rtabmap/", "Reg/"))]
        lines.append(f"  parameters: {len(summary['parameters'])} ({', '.join(grid)})")
    else:
        lines.append(f"  {summary['messages']} messages over {summary['duration_s']:.1f} s from {summary['start']}")
        width = max((len(t) for t in summary["topics"]), default=5)
        lines.append(f"  {'topic':<{width}}  {'type':<36} {'count':>7} {'rate Hz':>8} {'gaps':>5} {'seq gaps':>8}")
        for name, t in summary["topics"].items():
            lines.append(
                f"  {name:<{width}}  {t['type']:<36} {t['messages']:>7} {t.get('rate_hz', 0.0):>8.2f} "
                f"{t.get('stamp_gaps', 0):>5} {t.get('seq_gaps', '-'):>8}"
            )
    lines += [f"  warning: {w}" for w in summary.get("warnings", [])]
    return "\n".join(lines)

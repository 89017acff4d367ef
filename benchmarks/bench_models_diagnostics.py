"""Cheap diagnostics of PathNet's inputs, targets and decoding, on a split's val set (no training).

Run:
    .venv/bin/python -m benchmarks.bench_models_diagnostics --dataset sim-im \
        --checkpoint realim/models/weights/pathnet-gru-compact.pt --out runs/results/diagnostics.json

Five checks, each a table (path errors in mm at the protocol's horizons and their mean to 3 s):
  (a) targets: the soft-argmax of the L_map labels of the TRUE future (one-hot, the authors'; Gaussians of 1,
      2, 3 cells), with cell centres and with the authors' cell corners, and the share of true positions
      beyond the map's last cell centre (the soft-argmax cannot reach them);
  (b) frames: inputs and targets are in one actor frame: actor -> map round trip against the raw truth, and
      the share of true roots (history, future) standing on occupied local-map cells, beside the same map
      transposed and mirrored as controls that the check would catch a layout error;
  (c) the history encoding: the soft-argmax of the history heatmaps PathNet reads, against the history;
  (d) a trained checkpoint's heatmaps: its soft-argmax path, the argmax of the same heatmaps, their peak
      value, the softmax weight the soft-argmax puts farther than 1 m from the argmax cell (it pulls the
      estimate towards the map's middle, the last observed position), and the along-heading bias; with the
      refinement head, the refined path beside the soft-argmax alone;
  (e) path-only histories (tracking data): the root path of the whole model with every joint but the root
      missing from the history, against the full history and against PathNet's path alone.
The results are stored as JSON (--out) and printed as markdown tables.
"""

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from realim.benchmark.inputs import WindowDataset
from realim.benchmark.protocol import Protocol, load_protocol
from realim.benchmark.windows import to_actor, to_map
from realim.format.dataset import open_dataset
from realim.format.skeleton import ROOT
from realim.io import atomic_file
from realim.models.checkpoint import build_model, load_checkpoint
from realim.models.heatmaps import MapGeometry, binary_heatmaps, gaussian_heatmaps, soft_argmax
from realim.models.network import Forecaster

FAR_M = 1.0  # softmax weight farther than this from the argmax cell counts as the "background pull"


def _per_horizon(values: Tensor, protocol: Protocol, digits: int = 1) -> list[float]:
    """Mean of (N, F) values over each horizon's and each mean's future frames (the protocol's columns)."""
    return [round(float(values[:, list(h.frames)].mean()), digits) for h in (*protocol.horizons, *protocol.means)]


def _errors_mm(xy_m: Tensor, true_m: Tensor, protocol: Protocol) -> list[float]:
    """Mean planar error per horizon and mean, mm, of (N, F, 2) positions."""
    return _per_horizon((xy_m - true_m).norm(dim=-1) * 1000.0, protocol)


def targets(true_xy: Tensor, geometry: MapGeometry, protocol: Protocol, beta: float) -> dict[str, list[float]]:
    """(a) The soft-argmax of the labels of the true future, mm per horizon; and the share beyond the map."""
    onehot = soft_argmax(binary_heatmaps(true_xy, geometry), geometry, beta)
    rows = {
        "one-hot labels (authors), cell centres": _errors_mm(onehot, true_xy, protocol),
        "one-hot labels, cell corners (authors' decoding)": _errors_mm(onehot - geometry.cell_m / 2, true_xy, protocol),
    }
    for std in (1.0, 2.0, 3.0):
        decoded = soft_argmax(gaussian_heatmaps(true_xy, geometry, std), geometry, beta)
        rows[f"Gaussian labels, std {std:g} cells"] = _errors_mm(decoded, true_xy, protocol)
    edge = geometry.extent_m - geometry.cell_m / 2
    beyond = (true_xy.abs() > edge).any(-1).float() * 100.0
    rows["true position beyond the last cell centre, % of windows"] = _per_horizon(beyond, protocol)
    return rows


def _on_occupied(xy_m: Tensor, local_map: Tensor, geometry: MapGeometry) -> float:
    """% of (N, T, 2) actor-frame positions inside the map whose cell of the (N, S, S) map is occupied (> 0)."""
    n = geometry.size
    idx = torch.floor((xy_m + geometry.extent_m) / geometry.cell_m).long()
    inside = ((idx >= 0) & (idx < n)).all(-1)
    idx = idx.clamp(0, n - 1)
    rows = torch.arange(xy_m.shape[0])[:, None].expand(xy_m.shape[:2])
    occupied = local_map[rows, idx[..., 1], idx[..., 0]] > 0
    return round(100.0 * float(occupied[inside].float().mean()), 2)


def frames(ds: WindowDataset, geometry: MapGeometry) -> dict[str, Any]:
    """(b) The actor frame of inputs and targets: round trip to the raw truth, and the roots on the map."""
    history = to_actor(ds.history_map, ds.T_map_actor)
    future = to_actor(ds.future_map, ds.T_map_actor)
    round_trip = max(
        float(np.nanmax(np.abs(to_map(history, ds.T_map_actor) - ds.history_map))),
        float(np.nanmax(np.abs(to_map(future, ds.T_map_actor) - ds.future_map))),
    )
    h = torch.from_numpy(history[:, :, ROOT, :2])
    f = torch.from_numpy(future[:, :, ROOT, :2])
    m = torch.from_numpy(ds.local_map)
    controls = {"as built": m, "transposed (x <-> y)": m.transpose(-1, -2), "mirrored (y -> -y)": m.flip(-2)}
    return {
        "round_trip_max_abs_m": round_trip,
        "last_history_root_max_abs_m": float(np.abs(history[:, -1, ROOT]).max()),
        "future_1s_ahead_pct": round(100.0 * float((f[:, 4, 0] > 0).float().mean()), 1),
        "roots_on_occupied_pct": {
            name: {"history": _on_occupied(h, mm, geometry), "future": _on_occupied(f, mm, geometry)}
            for name, mm in controls.items()
        },
    }


def history_encoding(ds: WindowDataset, geometry: MapGeometry, std_cells: float, beta: float) -> dict[str, float]:
    """(c) The history heatmaps PathNet reads, decoded back by its soft-argmax, against the history."""
    h = torch.from_numpy(to_actor(ds.history_map, ds.T_map_actor)[:, :, ROOT, :2])
    decoded = soft_argmax(gaussian_heatmaps(h, geometry, std_cells), geometry, beta)
    e = (decoded - h).norm(dim=-1) * 1000.0
    edge = geometry.extent_m - geometry.cell_m / 2
    step = (h[:, 1:] - h[:, :-1]).norm(dim=-1) / geometry.cell_m
    return {
        "decode_error_mean_mm": round(float(e.mean()), 1),
        "decode_error_p99_mm": round(float(e.quantile(0.99)), 1),
        "beyond_map_pct": round(100.0 * float((h.abs() > edge).any(-1).float().mean()), 2),
        "step_between_frames_cells": round(float(step.mean()), 2),
        "std_cells": std_cells,
    }


@torch.no_grad()
def checkpoint_heatmaps(ds: WindowDataset, model: Forecaster, protocol: Protocol) -> dict[str, list[float]]:
    """(d) A trained PathNet's heatmaps on the val set: soft-argmax and argmax errors, peak, far weight, bias."""
    if model.pathnet is None:
        return {}
    geometry, beta = model.pathnet.geometry, model.pathnet.config.softargmax_beta
    history = torch.from_numpy(to_actor(ds.history_map, ds.T_map_actor))
    true_xy = torch.from_numpy(to_actor(ds.future_map, ds.T_map_actor)[:, :, ROOT, :2])
    maps, path = model.pathnet(torch.from_numpy(ds.local_map), history[:, :, ROOT, :2])
    soft = soft_argmax(maps, geometry, beta)
    n = geometry.size
    flat = maps.flatten(2)
    peak_idx = flat.argmax(-1)
    centres = -geometry.extent_m + (torch.arange(n, dtype=maps.dtype) + 0.5) * geometry.cell_m
    argmax_xy = torch.stack([centres[peak_idx % n], centres[peak_idx // n]], dim=-1)
    weights = torch.softmax(beta * flat, dim=-1)
    cell_xy = torch.stack(torch.meshgrid(centres, centres, indexing="xy"), dim=-1).reshape(-1, 2)  # [row, col]
    far = ((cell_xy[None, None] - argmax_xy[:, :, None]).norm(dim=-1) > FAR_M).float()
    refined = {} if model.pathnet.fc_refine is None else {"refined path error (soft-argmax + head), mm": path}
    return {
        "soft-argmax path error, mm": _errors_mm(soft, true_xy, protocol),
        **{name: _errors_mm(xy, true_xy, protocol) for name, xy in refined.items()},
        "argmax path error, mm": _errors_mm(argmax_xy, true_xy, protocol),
        "heatmap peak value": _per_horizon(flat.max(-1).values, protocol, 3),
        f"soft-argmax weight farther than {FAR_M:g} m from the argmax": _per_horizon(
            (weights * far).sum(-1), protocol, 3
        ),
        "along-heading bias (predicted - true x), mm": _per_horizon((path - true_xy)[..., 0] * 1000.0, protocol),
    }


@torch.no_grad()
def path_only(ds: WindowDataset, model: Forecaster, protocol: Protocol) -> dict[str, list[float]]:
    """(e) The whole model's root path with the full history and with a path-only one (every joint but the root
    missing, as tracking data gives), against PathNet's path alone (the two differ by any root offset of the pose)."""
    history = torch.from_numpy(to_actor(ds.history_map, ds.T_map_actor))
    true_xy = torch.from_numpy(to_actor(ds.future_map, ds.T_map_actor)[:, :, ROOT, :2])
    local_map = torch.from_numpy(ds.local_map)
    roots_only = torch.full_like(history, float("nan"))
    roots_only[:, :, ROOT] = history[:, :, ROOT]
    full, only = model(history, local_map), model(roots_only, local_map)
    return {
        "path alone (PathNet's, or TR's), mm": _errors_mm(full.path_xy, true_xy, protocol),
        "root of the poses, full history, mm": _errors_mm(full.joints[:, :, ROOT, :2], true_xy, protocol),
        "root of the poses, path-only history, mm": _errors_mm(only.joints[:, :, ROOT, :2], true_xy, protocol),
    }


def _table(title: str, columns: list[str], rows: dict[str, list[float]]) -> str:
    lines = [f"\n{title}\n", "| | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    lines += [f"| {name} | " + " | ".join(f"{v:g}" for v in values) + " |" for name, values in rows.items()]
    return "\n".join(lines)


def print_tables(result: dict[str, Any]) -> None:
    """Print a stored diagnostics result as markdown tables."""
    columns = result["columns"]
    print(f"{result['dataset']} split '{result['split']}', val set: {result['windows']} windows, {result['protocol']}")
    print(_table("(a) soft-argmax of the labels of the true future, mm", columns, result["targets"]))
    fr = result["frames"]
    print(
        f"\n(b) frames: actor -> map round trip max |error| {fr['round_trip_max_abs_m']:.2e} m; last history "
        f"root max |xyz| {fr['last_history_root_max_abs_m']:.2e} m; future ahead (x > 0) at 1 s in "
        f"{fr['future_1s_ahead_pct']} % of windows\n"
    )
    print("| local map | history roots on occupied cells, % | future roots on occupied cells, % |\n|---|---|---|")
    for name, pct in fr["roots_on_occupied_pct"].items():
        print(f"| {name} | {pct['history']} | {pct['future']} |")
    he = result["history_encoding"]
    print(
        f"\n(c) history heatmaps (std {he['std_cells']:g} cells) decoded by the soft-argmax: mean "
        f"{he['decode_error_mean_mm']} mm, 99th percentile {he['decode_error_p99_mm']} mm; history roots beyond the "
        f"map {he['beyond_map_pct']} %; {he['step_between_frames_cells']} cells between frames"
    )
    if result.get("checkpoint_heatmaps"):
        print(_table(f"(d) heatmaps of {result['checkpoint']}", columns, result["checkpoint_heatmaps"]))
    if result.get("path_only"):
        print(_table(f"(e) path-only histories, {result['checkpoint']}", columns, result["path_only"]))


def run(dataset: Path, split: str, protocol_name: str, checkpoint: Path | None) -> dict[str, Any]:
    """Every diagnostic on the val set of `split`, as a JSON-able record."""
    torch.set_num_threads(1)
    protocol = load_protocol(protocol_name)
    ds = WindowDataset(open_dataset(dataset), split, "val", protocol)
    geometry = MapGeometry.of(protocol.local_map)
    true_xy = torch.from_numpy(to_actor(ds.future_map, ds.T_map_actor)[:, :, ROOT, :2])
    result: dict[str, Any] = {
        "dataset": str(dataset),
        "split": split,
        "protocol": protocol.name,
        "windows": len(ds),
        "columns": list(protocol.labels),
        "targets": targets(true_xy, geometry, protocol, beta=100.0),
        "frames": frames(ds, geometry),
        "history_encoding": history_encoding(ds, geometry, std_cells=2.0, beta=100.0),
    }
    if checkpoint is not None:
        result["checkpoint"] = str(checkpoint)
        model = build_model(load_checkpoint(checkpoint))
        result["checkpoint_heatmaps"] = checkpoint_heatmaps(ds, model, protocol)
        result["path_only"] = path_only(ds, model, protocol)
    return result


def main() -> None:
    """Run the diagnostics, store them (--out) and print their tables; --show prints a stored file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path)
    parser.add_argument("--split", default="default")
    parser.add_argument("--protocol", default="realim-v1")
    parser.add_argument("--checkpoint", type=Path, help="a trained PathNet checkpoint for (d)")
    parser.add_argument("--out", type=Path, help="where to store the results (JSON)")
    parser.add_argument("--show", type=Path, help="print a stored result file instead of running")
    args = parser.parse_args()
    if args.show is not None:
        print_tables(json.loads(args.show.read_text()))
        return
    if args.dataset is None:
        parser.error("--dataset is required (or --show FILE)")
    result = run(args.dataset, args.split, args.protocol, args.checkpoint)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(args.out) as tmp:
            tmp.write_text(json.dumps(result, indent=1) + "\n")
    print_tables(result)


if __name__ == "__main__":
    main()

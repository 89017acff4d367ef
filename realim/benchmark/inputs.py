"""Model inputs of protocol windows: histories in the map and actor frames, actor transforms, local maps.

`WindowDataset` is the numpy dataset API training code uses; `export_inputs` writes the inputs of a set
WITHOUT its futures, for a hidden-test benchmark (`realim windows`).
"""

import json
from dataclasses import dataclass
from enum import StrEnum, unique
from pathlib import Path
from typing import Any

import numpy as np

from realim import __version__
from realim.benchmark.localmap import LocalMapper, partial_map, unknown_map
from realim.benchmark.protocol import Protocol
from realim.benchmark.windows import WindowIndex, actor_frames, split_index, to_actor
from realim.format.dataset import DatasetReader
from realim.io import atomic_file, write_npz
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayInt, NDArrayStr

__all__ = ["MapVariant", "WindowBatch", "WindowDataset", "export_inputs"]


@unique
class MapVariant(StrEnum):
    """Which local map a model sees: the full map, or the paper's ablations."""

    FULL = "full"
    PARTIAL = "partial"
    UNKNOWN = "unknown"


@dataclass(frozen=True)
class WindowBatch:
    """Inputs (and, for training, targets) of a batch of windows.

    Attributes:
        window_ids: (B,) ids "<sequence>.<start frame>".
        history_map: (B, H, 18, 3) float32 history in `map`, metres.
        history_actor: (B, H, 18, 3) float32 history in each window's actor frame, metres.
        T_map_actor: (B, 4, 4) float64 actor frame -> `map`.
        local_map: (B, size, size) float32 local occupancy (row = actor y, column = actor x).
        interpolated: (B,) True where the window holds interpolated frames.
        future_map: (B, F, 18, 3) float32 true future in `map`, or None when hidden.
        future_actor: (B, F, 18, 3) float32 true future in the actor frame, or None when hidden.
    """

    window_ids: NDArrayStr
    history_map: NDArrayF32
    history_actor: NDArrayF32
    T_map_actor: NDArrayF64
    local_map: NDArrayF32
    interpolated: NDArrayBool
    future_map: NDArrayF32 | None
    future_actor: NDArrayF32 | None


class WindowDataset:
    """The windows of one set of a dataset split, with their inputs, as numpy arrays.

    Local maps are computed once for every window when the dataset is opened (each environment's cloud is
    read and reduced to obstacle points once, however many sequences share it), so batches are plain indexing.
    """

    def __init__(
        self,
        dataset: DatasetReader,
        split: str,
        set_name: str,
        protocol: Protocol,
        *,
        map_variant: MapVariant = MapVariant.FULL,
    ) -> None:
        self.protocol = protocol
        self.index: WindowIndex = split_index(dataset, split, set_name, protocol)
        self.window_ids = self.index.window_ids()
        windows, self.interpolated = self.index.joints()
        history = windows[:, : protocol.history]
        self.T_map_actor = actor_frames(history, protocol)
        self.history_map = history
        self.future_map = windows[:, protocol.history :]
        self.local_map = self._local_maps(dataset, map_variant)

    def _local_maps(self, dataset: DatasetReader, variant: MapVariant) -> NDArrayF32:
        spec = self.protocol.local_map
        out = np.empty((len(self), spec.size, spec.size), dtype=np.float32)
        mapper = LocalMapper(self.protocol)
        for s, seq_id in enumerate(self.index.sequence_ids):
            sel = slice(int(self.index.offsets[s]), int(self.index.offsets[s + 1]))
            out[sel] = mapper.maps(dataset.sequence(seq_id), self.T_map_actor[sel])
        if variant is MapVariant.PARTIAL:
            return partial_map(out, spec)
        if variant is MapVariant.UNKNOWN:
            return unknown_map(out, spec)
        return out

    def __len__(self) -> int:
        return len(self.index)

    def batch(self, indices: NDArrayInt, *, with_future: bool = True) -> WindowBatch:
        """The inputs (and targets unless `with_future` is False) of the windows at `indices`."""
        idx = np.asarray(indices, dtype=np.int64)
        T = self.T_map_actor[idx]
        future = self.future_map[idx] if with_future else None
        return WindowBatch(
            window_ids=self.window_ids[idx],
            history_map=self.history_map[idx],
            history_actor=to_actor(self.history_map[idx], T),
            T_map_actor=T,
            local_map=self.local_map[idx],
            interpolated=self.interpolated[idx],
            future_map=future,
            future_actor=None if future is None else to_actor(future, T),
        )


def export_inputs(
    ds: WindowDataset,
    out: Path,
    *,
    dataset_meta: dict[str, str],
    split: str,
    set_name: str,
    indices: NDArrayInt | None = None,
    windows: dict[str, Any] | None = None,
) -> int:
    """Write the inputs of the windows at `indices` (default: every window), without futures, to an .npz.

    Arrays: window_id, history_map, history_actor, T_map_actor, local_map, interpolated (of the history only:
    the future's flags are withheld with it), and `metadata` (JSON text: protocol, its sha256, dataset, split,
    set, which windows, frames and units of each array).

    Args:
        windows: the rule that chose `indices`, recorded in the metadata (default: the protocol's stride).

    Returns:
        The window count.
    """
    idx = np.arange(len(ds)) if indices is None else np.asarray(indices, dtype=np.int64)
    b = ds.batch(idx, with_future=False)
    history_interpolated = np.any(ds.index.interpolated_frames(idx)[:, : ds.protocol.history], axis=-1)
    spec = ds.protocol.local_map
    meta = {
        "format": "realim-windows",
        "format_version": 1,
        "protocol": ds.protocol.name,
        "protocol_sha256": ds.protocol.sha256,
        "dataset": dataset_meta,
        "split": split,
        "set": set_name,
        "futures": "withheld",
        "windows": windows or {"rule": "stride", "stride": ds.protocol.stride},
        "arrays": {
            "history_map": "(W, H, 18, 3) float32, map frame, metres, coco17+hip_center",
            "history_actor": "(W, H, 18, 3) float32, actor frame (origin last history root, x heading, z up), m",
            "T_map_actor": "(W, 4, 4) float64, actor frame -> map",
            "local_map": f"(W, {spec.size}, {spec.size}) float32, row = actor y, column = actor x, "
            f"cell {spec.cell_m} m over +-{spec.extent_m} m, {spec.values}, unknown {spec.unknown_value}",
            "interpolated": "(W,) bool, the history holds interpolated frames",
        },
        "created_by": {"name": "realim", "version": __version__},
    }
    with atomic_file(out) as tmp:
        write_npz(
            tmp,
            {
                "window_id": b.window_ids,
                "history_map": b.history_map,
                "history_actor": b.history_actor,
                "T_map_actor": b.T_map_actor,
                "local_map": b.local_map,
                "interpolated": history_interpolated,
                "metadata": np.array(json.dumps(meta)),
            },
        )
    return int(idx.size)

"""The numpy dataset API and path-only data under a pedestrian-style protocol."""

import json
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from realim.benchmark.inputs import MapVariant, WindowDataset
from realim.benchmark.protocol import load_protocol, protocol_from_json
from realim.benchmark.score import load_truth, score_prediction
from realim.benchmark.windows import to_actor
from realim.format.dataset import Split, dataset_writer, open_dataset
from realim.models.baselines import predict_baseline

V1 = load_protocol("realim-v1")


def test_batches_are_consistent(sim_dataset: Path) -> None:
    wds = WindowDataset(open_dataset(sim_dataset), "default", "train", V1)
    idx = np.array([0, 7, len(wds) - 1])
    b = wds.batch(idx)
    assert b.history_map.shape == (3, 15, 18, 3) and b.future_map is not None and b.future_actor is not None
    assert np.allclose(b.future_actor, to_actor(b.future_map, b.T_map_actor), atol=1e-6)
    assert np.allclose(b.history_actor[:, -1, 17], 0.0, atol=1e-5)
    assert b.window_ids.tolist() == wds.window_ids[idx].tolist()
    hidden = wds.batch(idx, with_future=False)
    assert hidden.future_map is None and hidden.future_actor is None
    assert wds.local_map.max() > 0 and set(np.unique(wds.local_map)) <= set(range(7))
    partial = WindowDataset(open_dataset(sim_dataset), "default", "train", V1, map_variant=MapVariant.PARTIAL)
    assert (partial.local_map == -1).any() and np.array_equal(
        partial.local_map[:, :, :20], wds.local_map[:, :, :20]
    )  # the rear half (actor x < 0, columns 0-19) is kept


def pedestrian_protocol() -> dict[str, Any]:
    doc = json.loads(resources.files("realim.benchmark").joinpath("protocols", "realim-v1.json").read_text())
    doc.update(name="pedestrian-2.5hz", rate_hz=2.5, history=8, future=12,
               horizons=[{"label": "fde", "seconds": 4.8}], means=[{"label": "ade", "up_to_seconds": 4.8}])  # fmt: skip
    return doc


def test_path_only_dataset_scores_path_and_no_pose(sim_dataset: Path, tmp_path: Path) -> None:
    source = open_dataset(sim_dataset)
    with dataset_writer(tmp_path / "paths", "paths") as builder:
        for reader in source.sequences():
            seq = reader.load()
            joints = np.full_like(seq.human.joints_map, np.nan)
            joints[:, 17] = seq.human.joints_map[:, 17]
            conf = np.where(np.isnan(joints[..., 0]), 0.0, 1.0).astype(np.float32)
            builder.add(replace(seq, meta=replace(seq.meta, joints_present=(17,)),
                                human=replace(seq.human, joints_map=joints, conf=conf)))  # fmt: skip
        builder.add_split(Split("default", source.split("default").sets))
    ds = open_dataset(tmp_path / "paths")
    protocol = protocol_from_json(pedestrian_protocol())
    pred = predict_baseline("cv", ds, "default", "test", protocol)
    result = score_prediction(pred, load_truth(ds, "default", "test", protocol), protocol, bootstrap_rounds=50)
    fde_mm, ade_mm = result["path_mm"]["fde"], result["path_mm"]["ade"]
    assert list(result["path_mm"]) == ["fde", "ade"] and fde_mm is not None and ade_mm is not None
    assert fde_mm > ade_mm > 0
    assert result["pose_mm"] is None and result["ci95"]["pose_mm"] is None

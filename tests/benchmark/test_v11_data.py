"""The protocol's inputs and the scorer on format v1.1 data: no robot, no cloud, environments shared."""

import json
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from realim.benchmark.inputs import WindowDataset
from realim.benchmark.protocol import Protocol, load_protocol, protocol_from_json
from realim.benchmark.score import load_truth, score_prediction
from realim.errors import ProtocolError
from realim.format import environment as env_module
from realim.format import sequence as seq_module
from realim.format.dataset import Split, open_dataset
from realim.format.environment import ENVIRONMENTS
from realim.models.baselines import predict_baseline

V1 = load_protocol("realim-v1")


def grid_protocol() -> Protocol:
    """realim-v1 with local maps from the global 2D map instead of the cloud."""
    doc = json.loads((Path(__file__).parents[2] / "realim/benchmark/protocols/realim-v1.json").read_text())
    doc["name"] = "v1-grid"
    doc["local_map"]["source"] = "grid"
    return protocol_from_json(doc)


def counting(monkeypatch: pytest.MonkeyPatch, module: Any, name: str, counts: Counter[str]) -> None:
    """Count the calls of module.name (the real function still runs)."""
    real: Callable[..., Any] = getattr(module, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        counts[name] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, wrapper)


def test_a_cloud_protocol_on_a_cloudless_sequence_is_one_clear_error(bare_dataset: Path) -> None:
    with pytest.raises(ProtocolError) as err:
        WindowDataset(open_dataset(bare_dataset), "default", "test", V1)
    line = str(err.value)
    assert "\n" not in line and "has no point cloud (a map only)" in line
    assert "protocol 'realim-v1' builds local maps from one (local_map.source 'cloud')" in line
    assert "use a protocol whose local_map.source is 'grid'" in line


def test_grid_local_maps_of_sequences_without_robot_or_cloud_are_the_full_ones(
    sim_dataset: Path, bare_dataset: Path
) -> None:
    proto = grid_protocol()
    full = WindowDataset(open_dataset(sim_dataset), "default", "test", proto)
    stripped = WindowDataset(open_dataset(bare_dataset), "default", "test", proto)
    assert len(stripped) == len(full) > 50
    np.testing.assert_array_equal(stripped.local_map, full.local_map)
    np.testing.assert_array_equal(stripped.history_map, full.history_map)
    assert (full.local_map == 1).any() and (full.local_map == 0).any()


def test_sequences_without_a_robot_score_like_their_v1_originals(sim_dataset: Path, bare_dataset: Path) -> None:
    scores = []
    for path in (sim_dataset, bare_dataset):
        ds = open_dataset(path)
        pred = predict_baseline("cv", ds, "default", "test", V1)
        pred = replace(pred, joints=pred.joints + np.array([3.0, 3.0, 0.0], dtype=np.float32))  # 4 m off: through walls
        scores.append(score_prediction(pred, load_truth(ds, "default", "test", V1), V1, bootstrap_rounds=50))
    full, stripped = scores
    assert stripped["collision_rate"] == full["collision_rate"] and full["collision_rate"]["prediction"] > 0
    assert stripped == full


def test_a_shared_environment_is_read_once_for_all_its_sequences(
    sim_dataset: Path, shared_dataset: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    split = tmp_path / "all.json"  # every sequence in one set: two per building
    split.write_text(json.dumps(Split("all", {"all": tuple(open_dataset(shared_dataset).sequence_ids)}).to_json()))
    reads: Counter[str] = Counter()
    for module in (env_module, seq_module):
        counting(monkeypatch, module, "read_cloud", reads)
        counting(monkeypatch, module, "read_map", reads)
    ENVIRONMENTS.clear()
    ds = open_dataset(shared_dataset)
    train = WindowDataset(ds, str(split), "all", V1)
    truth = load_truth(ds, str(split), "all", V1)
    buildings = {ds.sequence(s).meta.building for s in truth.index.sequence_ids}
    assert len(truth.index.sequence_ids) > len(buildings)  # some building has several sequences
    assert reads == {"read_cloud": len(buildings), "read_map": len(buildings)}
    reads.clear()
    before = WindowDataset(open_dataset(sim_dataset), str(split), "all", V1)  # v1: one copy per sequence
    load_truth(open_dataset(sim_dataset), str(split), "all", V1)
    assert reads == {"read_cloud": len(truth.index.sequence_ids), "read_map": len(truth.index.sequence_ids)}
    np.testing.assert_array_equal(train.local_map, before.local_map)

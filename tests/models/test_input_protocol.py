"""A shipped checkpoint predicts under any protocol its inputs fit: gap bridging may differ, the rate may not."""

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from realim.benchmark.protocol import load_protocol, protocol_from_json
from realim.errors import ModelError
from realim.format.dataset import open_dataset
from realim.models.checkpoint import reference_checkpoint
from realim.models.predictor import predict_checkpoint

V1_FILE = Path(__file__).parents[2] / "realim/benchmark/protocols/realim-v1.json"


def v1_copy(name: str, **changes: Any) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(V1_FILE.read_text())
    doc["name"] = name
    doc.update(changes)
    return doc


def test_a_checkpoint_predicts_under_other_gap_rules_with_the_same_forecasts(sim_dataset: Path) -> None:
    ds = open_dataset(sim_dataset)
    strict = protocol_from_json(v1_copy("v1-strict-gaps", gaps={"max_interpolated_s": 0.0, "flag_interpolated": True}))
    assert strict.sha256 != load_protocol("realim-v1").sha256
    own = predict_checkpoint(reference_checkpoint(), ds, "default", "test", load_protocol("realim-v1"))
    other = predict_checkpoint(reference_checkpoint(), ds, "default", "test", strict)
    assert other.metadata["protocol"] == "v1-strict-gaps"
    # the gap rule changes which windows exist, not what the model sees: shared windows get the same forecast
    common, i_own, i_other = np.intersect1d(own.window_ids, other.window_ids, return_indices=True)
    assert common.size > 0
    np.testing.assert_array_equal(other.joints[i_other], own.joints[i_own])


def test_a_checkpoint_is_refused_under_another_history_rate(sim_dataset: Path) -> None:
    doc = v1_copy("v1-2.5hz", rate_hz=2.5)
    with pytest.raises(ModelError) as err:
        predict_checkpoint(
            reference_checkpoint(), open_dataset(sim_dataset), "default", "test", protocol_from_json(doc)
        )
    line = str(err.value)
    assert "\n" not in line
    assert "whose rate_hz differ from 'v1-2.5hz' (rate_hz 5.0 vs 2.5): the model reads" in line
    assert "predict with --protocol realim-v1" in line

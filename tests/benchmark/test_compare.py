"""Paired comparisons on forecasts whose errors are known: real differences found, none invented."""

import json
from dataclasses import replace

import numpy as np
import pytest
from known_errors import prediction, shifted_joints, walk_truth

from realim.benchmark.compare import (
    ComparisonRecord,
    Verdict,
    compare_errors,
    compare_predictions,
    distinguishable,
    format_comparison,
    window_errors,
)
from realim.benchmark.protocol import load_protocol
from realim.benchmark.score import Truth
from realim.errors import SubmissionError
from realim.schema import schema_errors

V1 = load_protocol("realim-v1")


@pytest.fixture(scope="module")
def walk() -> Truth:
    return walk_truth(V1, windows=600)


def compared(walk: Truth, shift_a: float, shift_b: float, sigma_m: float, seed: int) -> ComparisonRecord:
    """A against B on the walk: each the truth shifted along x, plus its own frame noise."""
    a = prediction(walk, shifted_joints(walk, V1, shift_a, sigma_m, seed), "a", V1)
    b = prediction(walk, shifted_joints(walk, V1, shift_b, sigma_m, seed + 10_000), "b", V1)
    return compare_predictions(a, b, walk, V1, rounds=400)


def test_an_exact_difference_is_found_exactly(walk: Truth) -> None:
    record = compared(walk, 0.1, 0.2, 0.0, seed=0)
    for label, row in record["path_mm"].items():
        assert row is not None, label
        assert row["difference_mm"] == pytest.approx(-100.0, abs=0.02)  # float32 joints 150 m out: 15 um steps
        assert row["ci95"] == pytest.approx([-100.0, -100.0], abs=0.02)
        assert row["verdict"] == Verdict.BETTER and row["p"] == 0.0
    assert record["verdict"] == "better" and distinguishable(record)
    assert record["pose_mm"] is not None and all(r is not None and r["p"] == 1.0 for r in record["pose_mm"].values())
    assert not distinguishable(record, metric="pose_mm", label="1.0s")
    with pytest.raises(ValueError, match="no metric 'ade' in a comparison record"):
        distinguishable(record, metric="ade")
    assert schema_errors(json.loads(json.dumps(record)), "compare") == []


def test_a_forecast_against_itself_is_not_distinguishable(walk: Truth) -> None:
    a = prediction(walk, shifted_joints(walk, V1, 0.3, 0.05, 3), "a", V1)
    record = compare_predictions(a, a, walk, V1, rounds=200)
    assert record["verdict"] == "not distinguishable" and not distinguishable(record)
    row = record["path_mm"]["mean3s"]
    assert row is not None and row["ci95"] == [0.0, 0.0] and row["p"] == 1.0


def test_a_real_difference_under_noise_is_found(walk: Truth) -> None:
    """Shifts 300 and 330 mm, frame noise sd 50 mm each: A is 30 mm better at every horizon, about 5 standard
    errors of the mean difference (6.4 mm over seeds). Whether intervals cover the truth: the next test and
    test_metrics' coverage tests."""
    for seed in range(5):
        record = compared(walk, 0.30, 0.33, 0.05, seed)
        assert record["verdict"] == "better", seed
        row = record["path_mm"]["mean3s"]
        assert row is not None and row["ci95"][1] < 0.0 and row["p"] < 0.01
    reverse = compared(walk, 0.33, 0.30, 0.05, seed=0)
    assert reverse["verdict"] == "worse"


def test_forecasts_differing_only_by_noise_are_rarely_told_apart(walk: Truth) -> None:
    """Same shift, independent noise: the true difference is zero, so about 5 % of seeds may call one better
    (binomial: at most 6 of 40 with probability 0.99); the p-values spread over (0, 1)."""
    calls, p_values = 0, []
    for seed in range(40):
        record = compared(walk, 0.3, 0.3, 0.05, seed)
        calls += record["verdict"] != "not distinguishable"
        row = record["path_mm"]["mean3s"]
        assert row is not None
        p_values.append(row["p"])
    assert calls <= 6, calls
    assert 0.3 < float(np.median(p_values)) < 0.7


def test_errors_of_one_forecast_compare_with_any_other_of_the_same_windows(walk: Truth) -> None:
    """What the server keeps per submission (WindowErrors) gives the same record as comparing predictions."""
    a = prediction(walk, shifted_joints(walk, V1, 0.25, 0.02, 1), "a", V1)
    b = prediction(walk, shifted_joints(walk, V1, 0.3, 0.02, 2), "b", V1)
    via_errors = compare_errors(window_errors(a, walk, V1), window_errors(b, walk, V1), rounds=300)
    direct = compare_predictions(a, b, walk, V1, rounds=300)
    assert via_errors["path_mm"] == direct["path_mm"] and via_errors["verdict"] == direct["verdict"] == "better"
    table = format_comparison(direct)
    assert "A is better than B at 95 % on path mean3s" in table and "p Holm" in table


def test_path_only_forecasts_compare_on_path_alone(walk: Truth) -> None:
    joints = shifted_joints(walk, V1, 0.2, 0.0, 0)
    joints[:, :, :17] = np.nan
    a = prediction(walk, joints, "path", V1)
    b = prediction(walk, shifted_joints(walk, V1, 0.3, 0.0, 0), "full", V1)
    record = compare_predictions(a, b, walk, V1, rounds=100)
    assert record["pose_mm"] is None and record["verdict"] == "better"
    assert not distinguishable(record, metric="pose_mm")
    assert "pose (mm): n/a" in format_comparison(record)


def test_forecasts_of_different_data_or_windows_are_refused(walk: Truth) -> None:
    a = prediction(walk, shifted_joints(walk, V1, 0.2, 0.0, 0), "a", V1)
    other = replace(a, metadata={**a.metadata, "dataset": {"name": "other", "version": "2"}})
    with pytest.raises(SubmissionError, match=r"B: made for dataset .*'other'.*, A for .*'walk'"):
        compare_predictions(a, other, walk, V1)
    older = replace(a, metadata={**a.metadata, "protocol_sha256": "0" * 64})
    with pytest.raises(SubmissionError, match=r"b.npz: made for protocol version"):
        compare_predictions(a, older, walk, V1, files=("a.npz", "b.npz"))
    errors = window_errors(a, walk, V1)
    fewer = replace(errors, window_ids=errors.window_ids[:-1], path_m=errors.path_m[:-1])
    with pytest.raises(SubmissionError, match="different windows"):
        compare_errors(errors, fewer)

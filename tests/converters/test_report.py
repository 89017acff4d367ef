"""The conversion report: typed records, their JSON, the complete schema, and what `realim validate` checks."""

import dataclasses
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from raw_recordings import converted, recording

from realim.converters.environment import OccupancyMapSource
from realim.converters.person import KeypointStats
from realim.converters.report import (
    ClockReport,
    ConversionReport,
    EnvironmentReport,
    KeyframeCounts,
    RobotReport,
    RtabmapReport,
    Spread,
    SyncResiduals,
    TopicReport,
)
from realim.format.validate import validate_path
from realim.schema import load_schema, schema_errors

REPORT = load_schema("report")
SIM = {"person_in_rear_view_fraction": 1.0, "robot_lead_m": {"median": 1.9, "within_1.5_2.5": 1.0}}
PROPS = REPORT["properties"]
# each record and the part of the schema that describes it
RECORDS: list[tuple[type, dict[str, Any]]] = [
    (SyncResiduals, PROPS["sync_residual_ms"]),
    (Spread, REPORT["$defs"]["spread_ms"]),
    (ClockReport, PROPS["clock"]),
    (KeypointStats, PROPS["keypoints"]),
    (RobotReport, PROPS["robot"]),
    (RtabmapReport, PROPS["rtabmap"]),
    (EnvironmentReport, PROPS["environment"]),
    (KeyframeCounts, PROPS["keyframes"]),
    (TopicReport, PROPS["topics"]["additionalProperties"]),
]


def _objects(schema: Any) -> list[dict[str, Any]]:
    """Every object schema with `properties` inside a schema."""
    if isinstance(schema, list):
        return [o for s in schema for o in _objects(s)]
    if not isinstance(schema, dict):
        return []
    inner = [o for v in schema.values() for o in _objects(v)]
    return [schema, *inner] if "properties" in schema else inner


def test_the_schema_describes_every_field_of_every_record() -> None:
    fields = [f.name for f in dataclasses.fields(ConversionReport)]
    assert REPORT["else"]["required"] == fields  # a converted report carries every field, in record order
    assert set(PROPS) == {*fields, "sim", "import"}  # import: sequences of realim import (docs/interop.md)
    for record, schema in RECORDS:
        names = [f.name for f in dataclasses.fields(record)]
        assert list(schema["properties"]) == names, record.__name__
        assert schema["required"] == names, record.__name__
    for obj in _objects(REPORT):
        assert obj["additionalProperties"] is False, sorted(obj["properties"])
        for name, prop in obj["properties"].items():
            assert prop.get("description"), name  # every key says what it is and in which unit


@pytest.mark.parametrize(("name", "map_from"), [("formats", "opt_map"), ("faulty", "local_grids")])
def test_converted_reports_are_complete_and_valid(
    tmp_path_factory: pytest.TempPathFactory, name: str, map_from: str
) -> None:
    report = json.loads((converted(tmp_path_factory, name) / "sequence.json").read_text())["report"]
    assert schema_errors(report, "report") == []
    assert list(report) == [f.name for f in dataclasses.fields(ConversionReport)]
    assert OccupancyMapSource(report["environment"]["map_from"]) is OccupancyMapSource(map_from)
    assert report["rtabmap"]["optimised_map"] is (map_from == "opt_map")


def test_a_simulated_truth_report_is_valid_and_checked(tmp_path_factory: pytest.TempPathFactory) -> None:
    truth = recording(tmp_path_factory, "formats") / "truth"
    report = json.loads((truth / "sequence.json").read_text())["report"]
    assert "sim" in report and schema_errors(report, "report") == [] and validate_path(truth) == []
    report["sim"]["robot_lead_m"]["median"] = -1.0
    assert [f for f, _ in schema_errors(report, "report")] == ["sim.robot_lead_m.median"]


def _set(path: list[str], value: Any) -> Callable[[dict[str, Any]], None]:
    def change(report: dict[str, Any]) -> None:
        node = report
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value(node[path[-1]]) if callable(value) else value

    return change


def _drop(key: str) -> Callable[[dict[str, Any]], None]:
    return lambda report: report.pop(key) and None


@pytest.mark.parametrize(
    ("change", "field", "message"),
    [
        (_set(["robot", "poses"], lambda v: v + 1), "report.robot.poses", "robot.npz holds"),
        (_set(["robot", "odometry"], lambda v: v - 1), "report.robot.odometry", "robot.npz holds"),
        (_set(["keyframes", "front"], lambda v: v + 1), "report.keyframes.front", "files list"),
        (_set(["environment", "cloud_points"], lambda v: v + 1), "report.environment.cloud_points", "cloud.ply holds"),
        (_set(["track_coverage"], lambda v: v / 2), "report.track_coverage", "keypoints give"),
        (_set(["keypoints", "with_person"], lambda v: v + 10_000), "report.keypoints", "with_person <= messages"),
        (_set(["rtabmap", "optimised_map"], lambda v: not v), "report.rtabmap.optimised_map", "map_from"),
        (_set(["environment", "map_from"], "rtabmap"), "report.environment.map_from", "is not one of"),
        (_set(["clock", "reference"], "rear camera"), "report.clock.reference", "'front camera' was expected"),
        (_set(["clock", "rear_drift_ppm"], "fast"), "report.clock.rear_drift_ppm", "is not of type 'number'"),
        (_set(["sync_residual_ms", "keypoints_to_depth"], {}), "report.sync_residual_ms.keypoints_to_depth", "'p95'"),
        (_set(["dropped_frames", "/yolov8/keypoints"], -1), "report.dropped_frames./yolov8/keypoints", "minimum"),
        (_set(["topics", "/yolov8/keypoints", "rate"], 15.0), "report.topics./yolov8/keypoints", "'rate' was"),
        (_set(["sim"], SIM), "report", "'robot' is not one of"),  # truth's figures in a converted report
        (_drop("late_messages"), "report", "'late_messages' is a required property"),
    ],
)
def test_validate_checks_every_report_key(
    tmp_path_factory: pytest.TempPathFactory,
    tmp_path: Path,
    change: Callable[[dict[str, Any]], None],
    field: str,
    message: str,
) -> None:
    """A report that disagrees with the schema or with the sequence's files: problems naming that key (only)."""
    out = tmp_path / "seq"
    shutil.copytree(converted(tmp_path_factory, "formats"), out)
    manifest = json.loads((out / "sequence.json").read_text())
    change(manifest["report"])
    (out / "sequence.json").write_text(json.dumps(manifest))
    problems = validate_path(out)
    assert problems and {p.field for p in problems} == {field}, problems
    assert any(message in p.message for p in problems), problems

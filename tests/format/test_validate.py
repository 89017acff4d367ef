"""Every validator rule, each pinned by a file broken in exactly that way."""

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from realim.errors import FormatError
from realim.format.validate import validate_dataset, validate_path, validate_sequence
from realim.io import read_npz, sha256_file, write_npz

Breaker = Callable[[Path], object]
Arrays = dict[str, np.ndarray]  # an .npz's arrays by name
Json = dict[str, Any]  # a parsed JSON object


def manifest(seq: Path) -> Json:
    return json.loads((seq / "sequence.json").read_text())


def save_manifest(seq: Path, m: Json) -> None:
    (seq / "sequence.json").write_text(json.dumps(m))


def refresh_checksum(seq: Path, name: str) -> None:
    """Record a changed file's checksum, so only the rule under test fires."""
    m = manifest(seq)
    m["files"][name] = {"sha256": sha256_file(seq / name), "bytes": (seq / name).stat().st_size}
    save_manifest(seq, m)


def edit_npz(name: str, edit: Callable[[Arrays], None]) -> Breaker:
    def breaker(seq: Path) -> None:
        arrays = read_npz(seq / name)
        edit(arrays)
        (seq / name).unlink()
        write_npz(seq / name, arrays)
        refresh_checksum(seq, name)

    return breaker


def edit_manifest(edit: Callable[[Json], None]) -> Breaker:
    def breaker(seq: Path) -> None:
        m = manifest(seq)
        edit(m)
        save_manifest(seq, m)

    return breaker


def edit_file(name: str, edit: Callable[[bytes], bytes], *, refresh: bool = True) -> Breaker:
    def breaker(seq: Path) -> None:
        (seq / name).write_bytes(edit((seq / name).read_bytes()))
        if refresh:
            refresh_checksum(seq, name)

    return breaker


def setitem(key: str, value: object) -> Callable[[dict[str, Any]], None]:
    return lambda d: d.__setitem__(key, value)


def human_t_repeat(a: Arrays) -> None:
    a["t"][5] = a["t"][4]


def human_partial_nan(a: Arrays) -> None:
    a["joints"][3, 2, 1] = np.nan


def human_root_nan(a: Arrays) -> None:
    a["joints"][7, 17] = np.nan
    a["conf"][7, 17] = 0


def human_missing_with_conf(a: Arrays) -> None:
    a["joints"][9, 4] = np.nan


def robot_skew(a: Arrays) -> None:
    a["T_map_base"][3, :3, :3] *= 1.01


def robot_bottom(a: Arrays) -> None:
    a["T_map_base"][2, 3, 0] = 0.5


def robot_nan(a: Arrays) -> None:
    a["T_map_base"][1, 0, 3] = np.inf


def drop_key(key: str) -> Callable[[dict[str, Any]], None]:
    return lambda d: d.pop(key)


def present_root_only(m: Json) -> None:
    m["joints_present"] = [17]


def map_res(m: Json) -> None:
    m["map"]["resolution_m"] = 0.1


def map_size(m: Json) -> None:
    m["map"]["width"] += 1


def arrays_desc(m: Json) -> None:
    m["arrays"]["robot.npz:t"]["shape"] = [1]


def cloud_count(m: Json) -> None:
    m["arrays"]["cloud.ply:vertex"]["shape"][0] += 1


def start_time(m: Json) -> None:
    m["time"]["start"] += 1.0


def rate(m: Json) -> None:
    m["rates_hz"]["human"] = 15.0


def pgm_levels(raw: bytes) -> bytes:
    return raw[:-10] + bytes([128]) * 10


def human_t_nan(a: Arrays) -> None:
    a["t"][3] = np.nan


def other_image(seq: Path) -> None:
    (seq / "other.pgm").write_bytes((seq / "map.pgm").read_bytes())
    edit_file("map.yaml", lambda b: b.replace(b"image: map.pgm", b"image: other.pgm"))(seq)


def cloud_nan(seq: Path) -> None:
    from realim.format.sequence import PointCloud, read_cloud, write_cloud

    cloud = read_cloud(seq / "cloud.ply")
    points = cloud.points_map.copy()
    points[0, 0] = np.nan
    (seq / "cloud.ply").unlink()
    write_cloud(seq / "cloud.ply", PointCloud(points, cloud.colors))
    refresh_checksum(seq, "cloud.ply")


def camera_skew(m: Json) -> None:
    m["cameras"]["rear"]["T_base_optical"][0][0] *= 1.1


def camera_bottom(m: Json) -> None:
    m["cameras"]["front"]["T_base_optical"][3] = [0.0, 0.0, 1.0, 1.0]


def camera_unknown_role(m: Json) -> None:
    m["cameras"]["side"] = m["cameras"]["rear"]


SEQUENCE_CASES: list[tuple[str, Breaker, str]] = [
    ("human t not finite", edit_npz("human.npz", human_t_nan), "1 stamps are not finite"),
    (
        "human t too short",
        edit_npz(
            "human.npz",
            lambda a: a.update(
                t=a["t"][:1], joints=a["joints"][:1], conf=a["conf"][:1], interpolated=a["interpolated"][:1]
            ),
        ),
        "needs at least 2 stamps, has 1",
    ),
    ("human conf shape", edit_npz("human.npz", lambda a: a.__setitem__("conf", a["conf"][:, :17])), "conf: must be"),
    (
        "human interpolated dtype",
        edit_npz("human.npz", lambda a: a.__setitem__("interpolated", a["interpolated"].astype(np.uint8))),
        "interpolated: must be",
    ),
    (
        "robot T shape",
        edit_npz("robot.npz", lambda a: a.__setitem__("T_map_base", a["T_map_base"][:, :3])),
        "T_map_base: must be",
    ),
    (
        "robot source dtype",
        edit_npz("robot.npz", lambda a: a.__setitem__("source", a["source"].astype(np.int64))),
        "source: must be",
    ),
    ("map other image", other_image, "image: names 'other.pgm', the sequence's image is 'map.pgm'"),
    ("cloud not finite", cloud_nan, "1 points are not finite"),
    ("manifest missing", lambda s: (s / "sequence.json").unlink(), "sequence.json: file: file is missing"),
    ("manifest not json", lambda s: (s / "sequence.json").write_text("{"), "not valid JSON"),
    ("manifest field missing", edit_manifest(drop_key("actor")), "'actor' is a required property"),
    ("manifest bad id", edit_manifest(setitem("id", "bad id!")), "id: 'bad id!' does not match"),
    ("manifest version", edit_manifest(setitem("format_version", 2)), "format_version: 2 is not one of [1, 1.1]"),
    ("file missing", lambda s: (s / "cloud.ply").unlink(), "cloud.ply: file: is missing"),
    ("file changed", edit_file("robot.npz", lambda b: b[:-1] + bytes([b[-1] ^ 1]), refresh=False), "checksum differs"),
    ("file grown", edit_file("map.pgm", lambda b: b + b"x", refresh=False), "bytes"),
    ("human array missing", edit_npz("human.npz", drop_key("conf")), "human.npz: conf: array is missing"),
    ("human unknown array", edit_npz("human.npz", setitem("extra", np.zeros(3))), "extra: unknown array"),
    ("human t dtype", edit_npz("human.npz", lambda a: a.__setitem__("t", a["t"].astype(np.float32))), "float64"),
    ("human t order", edit_npz("human.npz", human_t_repeat), "not strictly increasing at 1 places, first at index 5"),
    (
        "human joints shape",
        edit_npz("human.npz", lambda a: a.__setitem__("joints", a["joints"][:, :17])),
        "joints: must be",
    ),
    ("human partial nan", edit_npz("human.npz", human_partial_nan), "some but not all coordinates"),
    ("human root nan", edit_npz("human.npz", human_root_nan), "root joint (17) is not finite in 1 frames"),
    ("human conf range", edit_npz("human.npz", lambda a: a["conf"].__setitem__((0, 0), 1.5)), "in [0, 1]"),
    ("human missing conf", edit_npz("human.npz", human_missing_with_conf), "missing (NaN) joints have confidence"),
    ("human absent joints", edit_manifest(present_root_only), "not in joints_present but hold values"),
    ("human start time", edit_manifest(start_time), "disagrees with manifest time.start"),
    ("human rate", edit_manifest(rate), "disagrees with manifest rates_hz.human"),
    ("robot array missing", edit_npz("robot.npz", drop_key("T_map_base")), "T_map_base: array is missing"),
    ("robot rotation", edit_npz("robot.npz", robot_skew), "rotation not orthonormal"),
    ("robot bottom row", edit_npz("robot.npz", robot_bottom), "bottom row is not [0, 0, 0, 1] in 1 poses"),
    ("robot not finite", edit_npz("robot.npz", robot_nan), "1 poses are not finite"),
    ("robot source", edit_npz("robot.npz", lambda a: a["source"].__setitem__(0, 9)), "unknown pose source 9"),
    (
        "robot t order",
        edit_npz("robot.npz", lambda a: a.__setitem__("t", a["t"][::-1].copy())),
        "not strictly increasing",
    ),
    ("map yaml field", edit_file("map.yaml", lambda b: b.replace(b"resolution:", b"res:")), "'resolution' is missing"),
    (
        "map image name",
        edit_file("map.yaml", lambda b: b.replace(b"image: map.pgm", b"image: other.pgm")),
        "other.pgm: file: file is missing",
    ),
    ("map truncated", edit_file("map.pgm", lambda b: b[:-500]), "pixel data is truncated"),
    ("map levels", edit_file("map.pgm", pgm_levels), "levels [128] besides 0/205/254"),
    ("map resolution", edit_manifest(map_res), "disagrees with manifest map 0.1"),
    ("map size", edit_manifest(map_size), "manifest map is"),
    ("cloud not ply", edit_file("cloud.ply", lambda b: b"not a ply" + b), "not a PLY file"),
    ("cloud count", edit_manifest(cloud_count), "manifest arrays say"),
    ("arrays description", edit_manifest(arrays_desc), "arrays.robot.npz:t: describes float64 [1]"),
    ("camera rotation", edit_manifest(camera_skew), "cameras.rear.T_base_optical: rotation not orthonormal"),
    ("camera bottom row", edit_manifest(camera_bottom), "cameras.front.T_base_optical: must be finite with bottom"),
    ("camera role", edit_manifest(camera_unknown_role), "'side' is not one of ['front', 'rear']"),
    ("human pickled", lambda s: np.savez(s / "human.npz", t=np.array([{}], dtype=object)), "pickled objects"),
]


@pytest.fixture
def sequence_copy(sim_dataset: Path, tmp_path: Path) -> Path:
    first = json.loads((sim_dataset / "dataset.json").read_text())["sequences"][0]["path"]
    return Path(shutil.copytree(sim_dataset / first, tmp_path / first))


def test_simulated_dataset_is_valid(sim_dataset: Path) -> None:
    assert validate_path(sim_dataset) == []


@pytest.mark.parametrize(("name", "breaker", "expected"), SEQUENCE_CASES, ids=[c[0] for c in SEQUENCE_CASES])
def test_sequence_rule(sequence_copy: Path, name: str, breaker: Breaker, expected: str) -> None:
    assert validate_sequence(sequence_copy) == []
    breaker(sequence_copy)
    lines = [str(p) for p in validate_sequence(sequence_copy)]
    assert any(expected in line for line in lines), f"{name}: {expected!r} not in {lines}"


@pytest.fixture
def dataset_copy(sim_dataset: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(sim_dataset, tmp_path / "ds"))


def edit_json(path: Path, edit: Callable[[Json], None]) -> None:
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))


def split_overlap(ds: Path) -> None:
    path = ds / "splits" / "default.json"
    edit_json(path, lambda d: d["sets"]["train"].append(d["sets"]["test"][0]))
    edit_json(ds / "dataset.json", lambda d: d["splits"]["default"].__setitem__("sha256", sha256_file(path)))


def split_unknown(ds: Path) -> None:
    path = ds / "splits" / "default.json"
    edit_json(path, lambda d: d["sets"]["test"].append("zz_f1_seq9"))
    edit_json(ds / "dataset.json", lambda d: d["splits"]["default"].__setitem__("sha256", sha256_file(path)))


def dataset_duplicate(ds: Path) -> None:
    edit_json(ds / "dataset.json", lambda d: d["sequences"].append(d["sequences"][0]))


def dataset_building(ds: Path) -> None:
    edit_json(ds / "dataset.json", lambda d: d["sequences"][0].__setitem__("building", "zz"))


def sequence_manifest_changed(ds: Path) -> None:
    seq = ds / json.loads((ds / "dataset.json").read_text())["sequences"][0]["path"]
    edit_json(seq / "sequence.json", lambda d: d.__setitem__("description", "edited"))


def dataset_id(ds: Path) -> None:
    edit_json(ds / "dataset.json", lambda d: d["sequences"][1].__setitem__("id", "zz_f1_seq1"))


def split_name(ds: Path) -> None:
    path = ds / "splits" / "default.json"
    edit_json(path, lambda d: d.__setitem__("name", "other"))
    edit_json(ds / "dataset.json", lambda d: d["splits"]["default"].__setitem__("sha256", sha256_file(path)))


DATASET_CASES: list[tuple[str, Breaker, str]] = [
    ("sequence id disagrees", dataset_id, "sequences[1].id: 'zz_f1_seq1' but the sequence says"),
    ("split name disagrees", split_name, "name: is 'other', dataset.json lists it as 'default'"),
    ("dataset.json missing", lambda d: (d / "dataset.json").write_text("[]"), "is not of type 'object'"),
    (
        "sequence folder missing",
        lambda d: shutil.rmtree(next(p for p in d.iterdir() if (p / "sequence.json").exists())),
        "sequence folder or its sequence.json is missing",
    ),
    (
        "sequence manifest changed",
        sequence_manifest_changed,
        "sequence.json: sha256: checksum differs from dataset.json",
    ),
    ("duplicate id", dataset_duplicate, "is listed twice"),
    ("building disagrees", dataset_building, "'zz' but the sequence says"),
    (
        "split file changed",
        lambda d: edit_json(d / "splits" / "default.json", setitem("description", "x")),
        "default.json: sha256",
    ),
    ("split sets overlap", split_overlap, "is also in set"),
    ("split unknown sequence", split_unknown, "names sequence 'zz_f1_seq9', which the dataset lacks"),
]


@pytest.mark.parametrize(("name", "breaker", "expected"), DATASET_CASES, ids=[c[0] for c in DATASET_CASES])
def test_dataset_rule(dataset_copy: Path, name: str, breaker: Breaker, expected: str) -> None:
    breaker(dataset_copy)
    lines = [str(p) for p in validate_dataset(dataset_copy)]
    assert any(expected in line for line in lines), f"{name}: {expected!r} not in {lines}"


def test_validate_path_refuses_other_folders(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match=r"holds neither dataset\.json nor sequence\.json"):
        validate_path(tmp_path)
    with pytest.raises(FormatError, match="does not exist"):
        validate_path(tmp_path / "nope")


def test_checksums_can_be_skipped(sequence_copy: Path) -> None:
    edit_file("map.pgm", lambda b: b[:-1] + bytes([0 if b[-1] else 254]), refresh=False)(sequence_copy)
    assert any("checksum" in str(p) for p in validate_sequence(sequence_copy))
    assert validate_sequence(sequence_copy, checksums=False) == []

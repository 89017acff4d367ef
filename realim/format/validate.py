"""Validation of canonical sequences and datasets: schema, checksums and array checks, one problem per line."""

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from realim.errors import FormatError
from realim.format import dataset as ds
from realim.format import environment as env
from realim.format import sequence as sq
from realim.format.keyframes import KEYFRAMES_DIR, Camera
from realim.format.maps import PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN, read_map_yaml, read_pgm
from realim.format.skeleton import NUM_JOINTS, ROOT
from realim.geometry import rotation_error
from realim.io import read_json, read_npz, sha256_file
from realim.schema import schema_errors

__all__ = [
    "COVERAGE_TOL",
    "RATE_TOL",
    "ROTATION_TOL",
    "TIME_TOL_S",
    "Problem",
    "Problems",
    "validate_dataset",
    "validate_environment",
    "validate_path",
    "validate_sequence",
]

ROTATION_TOL: Final = 1e-6
TIME_TOL_S: Final = 1e-6
RATE_TOL: Final = 0.01  # relative agreement of the manifest's rates with the stamps
COVERAGE_TOL: Final = 1e-4  # the report's track coverage is rounded to 4 decimals


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file: which file, which field, what."""

    file: Path
    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.field}: {self.message}"


Problems = Iterator[Problem]


def _schema_problems(path: Path, document: Any, schema: str) -> Problems:
    for field, message in schema_errors(document, schema):
        yield Problem(path, field, message)


def _manifest(path: Path, schema: str) -> tuple[Any, list[Problem]]:
    """A manifest's parsed content (None if unreadable) and its schema problems."""
    try:
        manifest = read_json(path)
    except FormatError as err:
        return None, [Problem(path, "file", str(err).removeprefix(f"{path}: "))]
    return manifest, list(_schema_problems(path, manifest, schema))


def _checksum_problems(folder: Path, files: dict[str, dict[str, Any]]) -> Problems:
    for name, entry in files.items():
        path = folder / name
        if not path.is_file():
            yield Problem(path, "file", "is missing (listed in the manifest)")
            continue
        size = path.stat().st_size
        if size != entry.get("bytes"):
            yield Problem(path, "bytes", f"file has {size} bytes, manifest says {entry.get('bytes')}")
        elif sha256_file(path) != entry.get("sha256"):
            yield Problem(path, "sha256", "checksum differs from the manifest (file changed or corrupt)")


def _stamp_problems(path: Path, name: str, t: np.ndarray) -> Problems:
    if t.ndim != 1 or t.dtype != np.float64:
        yield Problem(path, name, f"must be a (N,) float64 array of seconds, got {t.dtype} {t.shape}")
        return
    if t.size < 2:
        yield Problem(path, name, f"needs at least 2 stamps, has {t.size}")
    if not np.isfinite(t).all():
        yield Problem(path, name, f"{int((~np.isfinite(t)).sum())} stamps are not finite")
    elif (bad := np.flatnonzero(np.diff(t) <= 0)).size:
        yield Problem(path, name, f"not strictly increasing at {bad.size} places, first at index {bad[0] + 1}")


def _human_problems(path: Path, a: dict[str, np.ndarray], manifest: dict[str, Any]) -> Problems:
    for key in ("t", "joints", "conf"):
        if key not in a:
            yield Problem(path, key, "array is missing")
    if any(k not in a for k in ("t", "joints", "conf")):
        return
    for key in sorted(set(a) - {"t", "joints", "conf", "interpolated"}):
        yield Problem(path, key, "unknown array (allowed: t, joints, conf, interpolated)")
    t, joints, conf = a["t"], a["joints"], a["conf"]
    stamp_problems = list(_stamp_problems(path, "t", t))
    yield from stamp_problems
    n = t.shape[0] if t.ndim == 1 else -1
    if joints.shape != (n, NUM_JOINTS, 3) or joints.dtype != np.float32:
        yield Problem(path, "joints", f"must be ({n}, 18, 3) float32, got {joints.dtype} {joints.shape}")
        return
    if conf.shape != (n, NUM_JOINTS) or conf.dtype != np.float32:
        yield Problem(path, "conf", f"must be ({n}, 18) float32, got {conf.dtype} {conf.shape}")
        return
    if "interpolated" in a and (a["interpolated"].shape != (n,) or a["interpolated"].dtype != np.bool_):
        yield Problem(
            path, "interpolated", f"must be ({n},) bool, got {a['interpolated'].dtype} {a['interpolated'].shape}"
        )
    finite = np.isfinite(joints)
    partial = finite.any(-1) & ~finite.all(-1)
    if partial.any():
        yield Problem(path, "joints", f"{int(partial.sum())} joints have some but not all coordinates NaN/inf")
    missing = ~finite.all(-1)
    if (bad := np.flatnonzero(missing[:, ROOT])).size:
        yield Problem(
            path,
            "joints",
            f"root joint (17) is not finite in {bad.size} frames, first at index {bad[0]}; every frame needs a root",
        )
    if not np.isfinite(conf).all() or (conf < 0).any() or (conf > 1).any():
        yield Problem(path, "conf", "confidences must be finite and in [0, 1]")
    elif (bad_fj := np.argwhere(missing & (conf != 0))).size:
        f, j = bad_fj[0]
        yield Problem(
            path, "conf", f"{len(bad_fj)} missing (NaN) joints have confidence != 0, first frame {f} joint {j}"
        )
    present = manifest.get("joints_present")
    if isinstance(present, list) and all(isinstance(j, int) and 0 <= j < NUM_JOINTS for j in present):
        absent = np.setdiff1d(np.arange(NUM_JOINTS), present)
        if absent.size and not missing[:, absent].all():
            yield Problem(path, "joints", f"joints {absent.tolist()} are not in joints_present but hold values")
    if not stamp_problems:
        yield from _span_problems(path, manifest, t)


def _span_problems(path: Path, manifest: dict[str, Any], t: np.ndarray) -> Problems:
    span = manifest.get("time", {})
    for key, value in (("start", t[0]), ("end", t[-1])):
        if isinstance(span.get(key), int | float) and abs(span[key] - value) > TIME_TOL_S:
            yield Problem(path, "t", f"first/last stamp {value:.6f} disagrees with manifest time.{key} {span[key]}")
    rate = manifest.get("rates_hz", {}).get("human")
    actual = 1.0 / float(np.median(np.diff(t)))
    if isinstance(rate, int | float) and abs(actual - rate) > RATE_TOL * max(rate, 1e-9):
        yield Problem(path, "t", f"median rate {actual:.3f} Hz disagrees with manifest rates_hz.human {rate}")


def _robot_problems(path: Path, a: dict[str, np.ndarray]) -> Problems:
    for key in ("t", "T_map_base", "source"):
        if key not in a:
            yield Problem(path, key, "array is missing")
    if any(k not in a for k in ("t", "T_map_base", "source")):
        return
    t, T, source = a["t"], a["T_map_base"], a["source"]
    yield from _stamp_problems(path, "t", t)
    m = t.shape[0] if t.ndim == 1 else -1
    if T.shape != (m, 4, 4) or T.dtype != np.float64:
        yield Problem(path, "T_map_base", f"must be ({m}, 4, 4) float64, got {T.dtype} {T.shape}")
        return
    if not np.isfinite(T).all():
        yield Problem(path, "T_map_base", f"{int((~np.isfinite(T)).any(axis=(1, 2)).sum())} poses are not finite")
        return
    if (bad := np.flatnonzero(np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(-1) > 0)).size:
        yield Problem(path, "T_map_base", f"bottom row is not [0, 0, 0, 1] in {bad.size} poses, first {bad[0]}")
    err = rotation_error(T[:, :3, :3])
    if (bad := np.flatnonzero(err > ROTATION_TOL)).size:
        yield Problem(
            path,
            "T_map_base",
            f"rotation not orthonormal (error {err.max():.2e} > {ROTATION_TOL}) in "
            f"{bad.size} poses, first at index {bad[0]}",
        )
    valid = [int(s) for s in sq.PoseSource]
    if source.shape != (m,) or source.dtype != np.uint8:
        yield Problem(path, "source", f"must be ({m},) uint8, got {source.dtype} {source.shape}")
    elif (bad := np.flatnonzero(~np.isin(source, valid))).size:
        yield Problem(path, "source", f"unknown pose source {int(source[bad[0]])} at index {bad[0]} (known: {valid})")


def _map_problems(folder: Path, manifest: dict[str, Any]) -> Problems:
    yaml_path = folder / sq.MAP_YAML
    try:
        meta = read_map_yaml(yaml_path)
        image = folder / str(meta["image"])
        pixels = read_pgm(image)
    except FormatError as err:
        path, _, message = str(err).partition(": ")
        yield Problem(Path(path), "file", message)
        return
    if image.name != sq.MAP_PGM:
        yield Problem(yaml_path, "image", f"names '{meta['image']}', the sequence's image is '{sq.MAP_PGM}'")
    spec = manifest.get("map", {})
    h, w = pixels.shape
    if (spec.get("width"), spec.get("height")) != (w, h):
        yield Problem(image, "size", f"image is {w}x{h}, manifest map is {spec.get('width')}x{spec.get('height')}")
    res = spec.get("resolution_m")
    if isinstance(res, int | float) and abs(float(meta["resolution"]) - res) > 1e-9:  # type: ignore[arg-type]
        yield Problem(yaml_path, "resolution", f"{meta['resolution']} disagrees with manifest map {res}")
    if meta.get("mode", "trinary") == "trinary":
        levels = np.unique(pixels)
        stray = np.setdiff1d(levels, [PGM_OCCUPIED, PGM_UNKNOWN, PGM_FREE])
        if stray.size:
            yield Problem(image, "pixels", f"trinary map holds levels {stray[:5].tolist()} besides 0/205/254")


def _cloud_problems(path: Path, manifest: dict[str, Any]) -> Problems:
    try:
        cloud = sq.read_cloud(path)
    except FormatError as err:
        yield Problem(path, "file", str(err).removeprefix(f"{path}: "))
        return
    points = cloud.points_map
    if not np.isfinite(points).all():
        yield Problem(path, "vertex", f"{int((~np.isfinite(points)).any(-1).sum())} points are not finite")
    described = manifest.get("arrays", {}).get("cloud.ply:vertex", {}).get("shape")
    if isinstance(described, list) and described[:1] != [points.shape[0]]:
        yield Problem(path, "vertex", f"holds {points.shape[0]} points, manifest arrays say {described[0]}")


def _array_description_problems(
    folder: Path, manifest: dict[str, Any], loaded: dict[str, dict[str, np.ndarray]]
) -> Problems:
    """The manifest's shape/dtype descriptions must match the npz arrays (catches swapped or stale files)."""
    described = manifest.get("arrays", {})
    for file_name, arrays in loaded.items():
        for key, array in arrays.items():
            spec = described.get(f"{file_name}:{key}")
            if spec is None:
                continue
            if list(array.shape) != spec.get("shape") or array.dtype.name != spec.get("dtype"):
                yield Problem(
                    folder / sq.MANIFEST,
                    f"arrays.{file_name}:{key}",
                    f"describes {spec.get('dtype')} {spec.get('shape')}, file holds "
                    f"{array.dtype.name} {list(array.shape)}",
                )


def _parts_problems(path: Path, manifest: dict[str, Any]) -> Problems:
    """What the manifest says the sequence holds must agree with its version and its `files`."""
    if manifest.get("format_version") == sq.V1:
        for key in ("absent", "environment"):
            if key in manifest:
                yield Problem(path, key, f"needs format_version {sq.FORMAT_VERSION} (a v1 sequence holds every part)")
    files = manifest.get("files")
    if not isinstance(files, dict):
        return  # reported by the schema
    needed = sq.data_files(manifest)
    for name in needed:
        if name not in files:
            yield Problem(path, f"files.{name}", "is not listed; list it, or say in 'absent' that the part is absent")
    for name in sorted(set(sq.DATA_FILES) - set(needed) & set(files)):
        yield Problem(path, f"files.{name}", "is listed, but the manifest's 'absent' or 'environment' says it is not")


def _environment_problems(folder: Path, *, checksums: bool) -> list[Problem]:
    """Every problem with a stored environment folder: manifest, checksums, map and cloud."""
    manifest, problems = _manifest(folder / env.ENVIRONMENT_FILE, "environment")
    if not isinstance(manifest, dict) or problems:
        return problems
    if checksums:
        problems.extend(_checksum_problems(folder, manifest["files"]))
    needed = [env.MAP_YAML, env.MAP_PGM] + ([] if "cloud" in manifest["absent"] else [env.CLOUD_FILE])
    for name in needed:
        if name not in manifest["files"]:
            problems.append(Problem(folder / env.ENVIRONMENT_FILE, f"files.{name}", "is not listed"))
    problems.extend(_map_problems(folder, manifest))
    if env.CLOUD_FILE in needed:
        problems.extend(_cloud_problems(folder / env.CLOUD_FILE, manifest))
    return problems


def validate_environment(path: Path, *, checksums: bool = True) -> list[Problem]:
    """Every problem with a stored environment folder (`environments/<id>/`), or an empty list."""
    return _environment_problems(Path(path), checksums=checksums)


def _shared_environment_problems(
    folder: Path, manifest: dict[str, Any], environments: Path | None, *, checksums: bool, whole: bool
) -> Problems:
    """A sequence's reference to a shared environment: present, unchanged, agreeing with the sequence.

    Args:
        whole: check the environment's own files too (for a sequence validated on its own).
    """
    ref, path = manifest["environment"], folder / sq.MANIFEST
    root = environments
    if root is None:
        dataset_root = sq.dataset_root_of(folder)
        if dataset_root is None:
            yield Problem(path, "environment", f"names '{ref['id']}', but no folder above holds a {ds.DATASET_FILE}")
            return
        root = dataset_root / env.ENVIRONMENTS_DIR
    env_folder = root / ref["id"]
    env_manifest_path = env_folder / env.ENVIRONMENT_FILE
    if not env_manifest_path.is_file():
        yield Problem(path, "environment", f"names '{ref['id']}', but {env_manifest_path} is missing")
        return
    if whole:
        yield from _environment_problems(env_folder, checksums=checksums)
    if checksums and sha256_file(env_manifest_path) != ref["manifest_sha256"]:
        yield Problem(env_manifest_path, "sha256", f"checksum differs from the one {path} records")
    env_manifest = read_json(env_manifest_path)
    if not isinstance(env_manifest, dict):
        return
    spec, env_spec = manifest.get("map", {}), env_manifest.get("map", {})
    for key in ("resolution_m", "width", "height"):
        if spec.get(key) != env_spec.get(key):
            yield Problem(path, f"map.{key}", f"is {spec.get(key)}, environment '{ref['id']}' has {env_spec.get(key)}")
    has_cloud = "cloud" not in env_manifest.get("absent", [])
    if has_cloud != (sq.Part.CLOUD not in manifest.get("absent", [])):
        held = "has a cloud" if has_cloud else "has no cloud"
        yield Problem(path, "absent", f"disagrees with environment '{ref['id']}', which {held}")


def validate_sequence(
    path: Path, *, checksums: bool = True, environments: Path | None = None, whole_environment: bool = True
) -> list[Problem]:
    """Every problem with a canonical sequence folder (format v1 or v1.1), or an empty list.

    Args:
        path: the sequence folder.
        checksums: verify each file's sha256 against the manifest.
        environments: the dataset's `environments/` folder (default: found above the sequence folder).
        whole_environment: check a shared environment's own files too (a dataset check does so once per
            environment instead).
    """
    folder = Path(path)
    manifest, problems = _manifest(folder / sq.MANIFEST, "sequence")
    if not isinstance(manifest, dict):
        return problems
    if checksums and isinstance(manifest.get("files"), dict):
        problems.extend(_checksum_problems(folder, manifest["files"]))
    problems.extend(_parts_problems(folder / sq.MANIFEST, manifest))
    needed = sq.data_files(manifest)
    loaded: dict[str, dict[str, np.ndarray]] = {}
    for name in (sq.HUMAN_FILE, sq.ROBOT_FILE):
        if name not in needed:
            continue
        try:
            loaded[name] = read_npz(folder / name)
        except FormatError as err:
            problems.append(Problem(folder / name, "file", str(err).removeprefix(f"{folder / name}: ")))
    if sq.HUMAN_FILE in loaded:
        problems.extend(_human_problems(folder / sq.HUMAN_FILE, loaded[sq.HUMAN_FILE], manifest))
    if sq.ROBOT_FILE in loaded:
        problems.extend(_robot_problems(folder / sq.ROBOT_FILE, loaded[sq.ROBOT_FILE]))
    if isinstance(manifest.get("environment"), dict):
        problems.extend(
            _shared_environment_problems(folder, manifest, environments, checksums=checksums, whole=whole_environment)
        )
    elif "environment" not in manifest:
        problems.extend(_map_problems(folder, manifest))
    if sq.CLOUD_FILE in needed:
        problems.extend(_cloud_problems(folder / sq.CLOUD_FILE, manifest))
    problems.extend(_array_description_problems(folder, manifest, loaded))
    problems.extend(_camera_problems(folder / sq.MANIFEST, manifest))
    if not any(p.field.split(".")[0] == "report" for p in problems):  # else the schema has said what is wrong
        problems.extend(_report_problems(folder / sq.MANIFEST, manifest, loaded.get(sq.ROBOT_FILE, {})))
    return problems


def _report_problems(path: Path, manifest: dict[str, Any], robot: dict[str, np.ndarray]) -> Problems:
    """A conversion report must agree with the files it describes (the schema has checked its fields).

    Simulator truth (a report with `sim`) carries none of the fields compared here.
    """
    report = manifest.get("report")
    if not isinstance(report, dict) or "sim" in report or "robot" not in report:
        return
    if "source" in robot:  # the robot poses by source: "poses" is all of them
        source = robot["source"]
        held = {"poses": int(source.shape[0])} | {
            s.name.lower(): int((source == s).sum()) for s in sq.PoseSource if s is not sq.PoseSource.TRUTH
        }
        for key, value in held.items():
            if report["robot"][key] != value:
                yield Problem(path, f"report.robot.{key}", f"is {report['robot'][key]}, {sq.ROBOT_FILE} holds {value}")
    described = manifest.get("arrays", {}).get(f"{sq.CLOUD_FILE}:vertex", {}).get("shape")
    points = report["environment"]["cloud_points"]
    if isinstance(described, list) and described[:1] != [points]:
        yield Problem(path, "report.environment.cloud_points", f"is {points}, {sq.CLOUD_FILE} holds {described[0]}")
    files = manifest.get("files", {})
    for camera in Camera:
        held = sum(name.startswith(f"{KEYFRAMES_DIR}/") and name.endswith(f"_{camera.value}.jpg") for name in files)
        if report["keyframes"][camera.value] != held:
            yield Problem(
                path, f"report.keyframes.{camera.value}", f"is {report['keyframes'][camera.value]}, files list {held}"
            )
    kp = report["keypoints"]
    if abs(report["track_coverage"] - kp["lifted_frames"] / kp["messages"]) > COVERAGE_TOL:
        yield Problem(
            path,
            "report.track_coverage",
            f"is {report['track_coverage']}, keypoints give {kp['lifted_frames']}/{kp['messages']}",
        )
    if not kp["lifted_frames"] <= kp["depth_matched"] <= kp["with_person"] <= kp["messages"]:
        yield Problem(path, "report.keypoints", "needs lifted_frames <= depth_matched <= with_person <= messages")
    if report["rtabmap"]["optimised_map"] != (report["environment"]["map_from"] == "opt_map"):
        yield Problem(path, "report.rtabmap.optimised_map", "disagrees with environment.map_from")


def _camera_problems(path: Path, manifest: dict[str, Any]) -> Problems:
    """Each recorded camera mount must be a rigid transform (the schema checks the fields' types)."""
    cameras = manifest.get("cameras")
    for name, doc in cameras.items() if isinstance(cameras, dict) else ():
        T = np.array(doc.get("T_base_optical") if isinstance(doc, dict) else None, dtype=object)
        if T.shape != (4, 4) or not all(isinstance(v, int | float) for v in T.flat):
            continue  # reported by the schema
        T = T.astype(np.float64)
        if not np.isfinite(T).all() or np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > 0:
            yield Problem(path, f"cameras.{name}.T_base_optical", "must be finite with bottom row [0, 0, 0, 1]")
        elif (err := float(rotation_error(T[:3, :3]))) > ROTATION_TOL:
            yield Problem(path, f"cameras.{name}.T_base_optical", f"rotation not orthonormal (error {err:.2e})")


def _split_problems(folder: Path, name: str, entry: dict[str, Any], ids: set[str], checksums: bool) -> Problems:
    path = folder / str(entry.get("path", ""))
    try:
        split = read_json(path)
    except FormatError as err:
        yield Problem(path, "file", str(err).removeprefix(f"{path}: "))
        return
    if checksums and sha256_file(path) != entry.get("sha256"):
        yield Problem(path, "sha256", "checksum differs from dataset.json (file changed or corrupt)")
    errors = list(_schema_problems(path, split, "split"))
    yield from errors
    if errors:
        return
    if split["name"] != name:
        yield Problem(path, "name", f"is '{split['name']}', dataset.json lists it as '{name}'")
    owner: dict[str, str] = {}
    for set_name, members in split["sets"].items():
        for seq_id in members:
            if seq_id not in ids:
                yield Problem(path, f"sets.{set_name}", f"names sequence '{seq_id}', which the dataset lacks")
            elif seq_id in owner:
                yield Problem(path, f"sets.{set_name}", f"sequence '{seq_id}' is also in set '{owner[seq_id]}'")
            owner[seq_id] = set_name


def validate_dataset(path: Path, *, checksums: bool = True) -> list[Problem]:
    """Every problem with a dataset folder and each of its sequences and splits, or an empty list."""
    folder = Path(path)
    manifest_path = folder / ds.DATASET_FILE
    manifest, problems = _manifest(manifest_path, "dataset")
    if problems:
        return problems
    environments = manifest.get("environments", {})
    if environments and manifest["format_version"] == ds.V1:
        problems.append(Problem(manifest_path, "environments", f"needs format_version {ds.FORMAT_VERSION}"))
    for env_id, env_entry in environments.items():
        problems.extend(_dataset_environment_problems(folder, env_id, env_entry, checksums))
    ids: set[str] = set()
    for i, entry in enumerate(manifest["sequences"]):
        seq_folder = folder / entry["path"]
        if entry["id"] in ids:
            problems.append(Problem(manifest_path, f"sequences[{i}].id", f"'{entry['id']}' is listed twice"))
        ids.add(entry["id"])
        seq_manifest_path = seq_folder / sq.MANIFEST
        if not seq_manifest_path.is_file():
            problems.append(Problem(seq_folder, "folder", "sequence folder or its sequence.json is missing"))
            continue
        if checksums and sha256_file(seq_manifest_path) != entry["manifest_sha256"]:
            problems.append(Problem(seq_manifest_path, "sha256", "checksum differs from dataset.json"))
        seq_problems = validate_sequence(
            seq_folder, checksums=checksums, environments=folder / env.ENVIRONMENTS_DIR, whole_environment=False
        )
        problems.extend(seq_problems)
        if not seq_problems:
            seq_manifest = read_json(seq_manifest_path)
            ref = seq_manifest.get("environment")
            if ref is not None and ref["id"] not in environments:
                problems.append(
                    Problem(seq_manifest_path, "environment", f"names '{ref['id']}', which dataset.json does not list")
                )
            for key in ("id", "building"):
                if seq_manifest[key] != entry[key]:
                    problems.append(
                        Problem(
                            manifest_path,
                            f"sequences[{i}].{key}",
                            f"'{entry[key]}' but the sequence says '{seq_manifest[key]}'",
                        )
                    )
    for name, entry in manifest["splits"].items():
        problems.extend(_split_problems(folder, name, entry, ids, checksums))
    return problems


def _dataset_environment_problems(folder: Path, env_id: str, entry: dict[str, Any], checksums: bool) -> Problems:
    """One environment dataset.json lists: present, unchanged, valid, and the one it says."""
    env_folder = folder / env.ENVIRONMENTS_DIR / env_id
    env_manifest_path = env_folder / env.ENVIRONMENT_FILE
    if not env_manifest_path.is_file():
        yield Problem(env_folder, "folder", "environment folder or its environment.json is missing")
        return
    if checksums and sha256_file(env_manifest_path) != entry["manifest_sha256"]:
        yield Problem(env_manifest_path, "sha256", "checksum differs from dataset.json")
    env_problems = _environment_problems(env_folder, checksums=checksums)
    yield from env_problems
    if not env_problems:
        env_manifest = read_json(env_manifest_path)
        for key, expected in (("id", env_id), ("building", entry["building"])):
            if env_manifest[key] != expected:
                yield Problem(env_manifest_path, key, f"is '{env_manifest[key]}', dataset.json says '{expected}'")


def validate_path(path: Path, *, checksums: bool = True) -> list[Problem]:
    """Validate a dataset folder (has dataset.json), a sequence folder (sequence.json) or a stored environment
    (environment.json).

    Raises:
        FormatError: the path is neither.
    """
    path = Path(path)
    if (path / ds.DATASET_FILE).is_file():
        return validate_dataset(path, checksums=checksums)
    if (path / sq.MANIFEST).is_file():
        return validate_sequence(path, checksums=checksums)
    if (path / env.ENVIRONMENT_FILE).is_file():
        return validate_environment(path, checksums=checksums)
    what = "does not exist" if not path.exists() else f"holds neither {ds.DATASET_FILE} nor {sq.MANIFEST}"
    msg = f"{path}: {what}; pass a realim dataset or sequence folder"
    raise FormatError(msg)

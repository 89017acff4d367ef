"""Turning a dataset's per-sequence environment copies into shared environments (format v1.1), atomically.

Sequences of one building whose map.yaml, map.pgm and cloud.ply are byte-identical (by their manifests'
checksums, verified first) come to refer to one `environments/<id>/` folder. Every other file is hard-linked
(copied where the file system cannot link) into a new dataset folder built aside; it replaces the dataset, or
appears at a new path, only once it is complete and valid.
"""

import os
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from realim.errors import FormatError
from realim.format import dataset as ds
from realim.format import environment as env
from realim.format import sequence as sq
from realim.format.validate import validate_dataset
from realim.io import atomic_dir, read_json, refuse_existing, sha256_file, write_json

__all__ = ["ShareReport", "share_environments"]

ENV_FILES: Final = (env.MAP_YAML, env.MAP_PGM, env.CLOUD_FILE)


@dataclass(frozen=True)
class ShareReport:
    """What `share_environments` did.

    Attributes:
        path: the dataset written.
        environments: environment id -> ids of the sequences that now refer to it (made by this run).
        bytes_saved: bytes of the environment copies no longer stored.
    """

    path: Path
    environments: dict[str, tuple[str, ...]]
    bytes_saved: int


def _link_or_copy(src: str, dst: str) -> None:
    """Hard-link a file, or copy it where the file system cannot link."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _rewrite_json(path: Path, obj: Any) -> None:
    """Replace a (possibly hard-linked) JSON file by a new one, leaving the file it was linked to untouched."""
    path.unlink()
    write_json(path, obj)


def _groups(dataset: ds.DatasetReader) -> dict[tuple[str, ...], list[dict[str, Any]]]:
    """Sequences that store their own environment, grouped by building and environment file checksums."""
    groups: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for entry in dataset.manifest["sequences"]:
        manifest = read_json(dataset.path / entry["path"] / sq.MANIFEST)
        if "environment" in manifest:
            continue  # shares one already
        files = manifest["files"]
        key = (manifest["building"], *(files[name]["sha256"] if name in files else "-" for name in ENV_FILES))
        groups.setdefault(key, []).append(entry)
    return groups


def _new_id(building: str, taken: set[str]) -> str:
    """The building's code, or `<building>.<k>` with the least k >= 2 not taken."""
    k, candidate = 1, building
    while candidate in taken:
        k += 1
        candidate = f"{building}.{k}"
    taken.add(candidate)
    return candidate


def _share_group(root: Path, env_id: str, entries: list[dict[str, Any]]) -> tuple[dict[str, Any], int]:
    """Move one group's environment into `environments/<env_id>/` of the new tree and point its sequences there.

    Returns:
        The dataset.json environment entry and the bytes of the copies removed.
    """
    first = read_json(root / entries[0]["path"] / sq.MANIFEST)
    names = [name for name in ENV_FILES if name in first["files"]]
    folder = root / env.ENVIRONMENTS_DIR / env_id
    folder.mkdir(parents=True)
    for name in names:
        (root / entries[0]["path"] / name).rename(folder / name)
    cloud = first["arrays"].get(f"{env.CLOUD_FILE}:vertex") if env.CLOUD_FILE in names else None
    ids = [e["id"] for e in entries]
    manifest = env.environment_manifest(
        env_id,
        first["building"],
        map_spec=first["map"],
        cloud=cloud,
        files={name: first["files"][name] for name in names},
        source={"kind": "shared", "from_sequences": ids, "by": "realim dataset share-environments"},
    )
    write_json(folder / env.ENVIRONMENT_FILE, manifest)
    env_sha = sha256_file(folder / env.ENVIRONMENT_FILE)
    saved = 0
    for entry in entries:
        seq_folder = root / entry["path"]
        seq_manifest = read_json(seq_folder / sq.MANIFEST)
        for name in names:
            if (seq_folder / name).exists():  # the first sequence's copies moved into the environment
                saved += (seq_folder / name).stat().st_size
                (seq_folder / name).unlink()
        seq_manifest["format_version"] = sq.FORMAT_VERSION
        seq_manifest["environment"] = {"id": env_id, "manifest_sha256": env_sha}
        seq_manifest["files"] = {k: v for k, v in seq_manifest["files"].items() if k not in names}
        seq_manifest["arrays"].pop(f"{env.CLOUD_FILE}:vertex", None)
        _rewrite_json(seq_folder / sq.MANIFEST, seq_manifest)
        entry["manifest_sha256"] = sha256_file(seq_folder / sq.MANIFEST)
    return {"building": first["building"], "manifest_sha256": env_sha}, saved


def _build(source: ds.DatasetReader, tmp: Path) -> ShareReport:
    """Write the shared-environment version of a dataset into the empty folder `tmp`."""
    shutil.copytree(source.path, tmp, copy_function=_link_or_copy, dirs_exist_ok=True)
    manifest = read_json(source.path / ds.DATASET_FILE)
    entries = {e["id"]: e for e in manifest["sequences"]}
    environments = dict(manifest.get("environments", {}))
    taken = set(environments)
    made: dict[str, tuple[str, ...]] = {}
    saved = 0
    for (building, *_), group in _groups(source).items():
        env_id = _new_id(building, taken)
        environments[env_id], group_saved = _share_group(tmp, env_id, [entries[e["id"]] for e in group])
        made[env_id] = tuple(e["id"] for e in group)
        saved += group_saved
    manifest["format_version"] = ds.FORMAT_VERSION
    manifest["environments"] = dict(sorted(environments.items()))
    _rewrite_json(tmp / ds.DATASET_FILE, manifest)
    if problems := validate_dataset(tmp, checksums=False):
        msg = f"{source.path}: sharing environments made an invalid dataset ({problems[0]}); nothing was changed"
        raise FormatError(msg)
    return ShareReport(path=source.path, environments=made, bytes_saved=saved)


def _swap(new: Path, target: Path) -> None:
    """Put folder `new` where folder `target` is, then delete the old one (restored if the move fails)."""
    old = target.parent / f".{target.name}.old-{uuid.uuid4().hex[:8]}"
    target.rename(old)
    try:
        new.rename(target)
    except BaseException:
        old.rename(target)
        raise
    shutil.rmtree(old)


def share_environments(dataset: Path, *, out: Path | None = None) -> ShareReport:
    """Store each building's identical environment copies once and let its sequences refer to it.

    Args:
        dataset: the dataset folder.
        out: write the result there instead of replacing `dataset`.

    Raises:
        FormatError: the dataset is invalid (first problem named); nothing is changed.
        OutputExistsError: `out` exists.
    """
    dataset = Path(dataset).resolve()  # "." or a trailing slash still names the folder to swap
    source = ds.open_dataset(dataset)
    if problems := validate_dataset(dataset):  # checksums included: copies are matched by them
        msg = f"{dataset}: {len(problems)} problem(s), first {problems[0]}; fix them (realim validate) first"
        raise FormatError(msg)
    if out is not None:
        refuse_existing(out)
        with atomic_dir(out) as tmp:
            report = _build(source, tmp)
        return ShareReport(path=out, environments=report.environments, bytes_saved=report.bytes_saved)
    staging = dataset.parent / f".{dataset.name}.share-{uuid.uuid4().hex[:8]}"
    with atomic_dir(staging) as tmp:
        report = _build(source, tmp)
    try:
        _swap(staging, dataset)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return report

"""A site's configuration (site.yaml): its dataset, its phases and their limits.

The file is read once when a site is made (`realim leaderboard init`); the phases it names are then rows of the
site's database, which `realim leaderboard admin phase ...` changes (so opening or closing a phase never edits a
file a host wrote by hand).
"""

import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import yaml

from realim.errors import RealimError

__all__ = [
    "DEFAULT_SCORE_TIMEOUT_S",
    "DEFAULT_UPLOAD_MB",
    "Limits",
    "PhaseConfig",
    "SiteConfig",
    "SiteError",
    "config_to_dict",
    "load_site_config",
    "phase_from_dict",
    "site_config",
]

DEFAULT_UPLOAD_MB: Final = 256  # a 2,342-window file is 7.6 MiB; samples (K = 20) make it about 150 MiB
DEFAULT_SCORE_TIMEOUT_S: Final = 600.0  # a 2,342-window file scores in about 1 s; room for big files and truths


class SiteError(RealimError):
    """A site folder, its configuration or a request to the site is invalid."""


@dataclass(frozen=True)
class Limits:
    """Submission limits of one team in one phase.

    Attributes:
        per_day: submissions in any rolling 24 hours.
        total: submissions over the phase.
        in_flight: submissions queued or running at once.
        count_failed: whether a file that fails scoring counts against the limits (refused uploads never do,
            nor do system errors or cancelled submissions).
    """

    per_day: int = 5
    total: int = 100
    in_flight: int = 2
    count_failed: bool = False


@dataclass(frozen=True)
class PhaseConfig:
    """One phase of the benchmark: a set of a split scored under a protocol between two dates.

    Attributes:
        name: the phase's name in URLs ("test").
        split: split name of the dataset, or a split file.
        set_name: the scored set ("test").
        protocol: protocol name or file.
        opens: when uploads open (UTC).
        closes: when uploads close and the private half is revealed (UTC); None keeps it open.
        public: whether its board is readable without an admin token.
        hidden: score and serve only the windows of the protocol's hidden-phase rule, so that no served history
            holds a scored future (realim.benchmark.hidden); False scores every window of the set (for a
            validation phase whose futures are public anyway).
        private_share: share of the set's sequences held back as the private half (0: no private half).
        limits: the per-team limits.
        max_upload_mb: size cap of one upload, MiB.
        followahead: show the follow-ahead task board (realim.followahead) beside the main one; a phase that is
            not hidden needs a protocol of stride 1 for it (docs/leaderboard.md, "The follow-ahead board").
    """

    name: str
    split: str = "default"
    set_name: str = "test"
    protocol: str = "realim-v1"
    opens: dt.datetime = field(default_factory=lambda: dt.datetime.now(dt.UTC))
    closes: dt.datetime | None = None
    public: bool = True
    hidden: bool = True
    private_share: float = 0.5
    limits: Limits = field(default_factory=Limits)
    max_upload_mb: int = DEFAULT_UPLOAD_MB
    followahead: bool = True


@dataclass(frozen=True)
class SiteConfig:
    """A whole site.

    Attributes:
        title: shown on every page.
        dataset: the dataset folder holding the ground truth (read by the workers, never served).
        phases: the phases, at least one.
        lease_s: how long a worker's claim on a job lasts without a heartbeat.
        max_attempts: tries of a job that keeps hitting system errors before it is marked `error`.
        database: an SQLAlchemy URL (`postgresql+psycopg://...`); None: the SQLite file in the site folder.
        score_timeout_s: the longest one scoring may take (reading and checking the stored file, loading the
            phase's truth in a fresh scoring process, scoring); a job over it is ended and counts as a system
            error (retried, then `error`).
    """

    title: str
    dataset: Path
    phases: tuple[PhaseConfig, ...]
    lease_s: float = 30.0
    max_attempts: int = 3
    database: str | None = None
    score_timeout_s: float = DEFAULT_SCORE_TIMEOUT_S


def _when(value: Any, where: str) -> dt.datetime:
    if isinstance(value, dt.datetime):
        stamp = value
    elif isinstance(value, dt.date):
        stamp = dt.datetime(value.year, value.month, value.day)
    elif isinstance(value, str):
        try:
            stamp = dt.datetime.fromisoformat(value)
        except ValueError as err:
            msg = f"{where}: '{value}' is not an ISO 8601 date (e.g. 2027-03-01T00:00:00Z)"
            raise SiteError(msg) from err
    else:
        msg = f"{where}: expected an ISO 8601 date, got {value!r}"
        raise SiteError(msg)
    return stamp if stamp.tzinfo else stamp.replace(tzinfo=dt.UTC)


def _take(doc: dict[str, Any], allowed: dict[str, type | tuple[type, ...]], where: str) -> dict[str, Any]:
    """The known keys of a mapping, each type-checked; an unknown key is an error (a typo never passes)."""
    unknown = sorted(set(doc) - set(allowed))
    if unknown:
        msg = f"{where}: unknown key '{unknown[0]}' (known: {', '.join(sorted(allowed))})"
        raise SiteError(msg)
    for key, kind in allowed.items():
        if key in doc and doc[key] is not None and not isinstance(doc[key], kind):
            msg = f"{where}.{key}: expected {getattr(kind, '__name__', kind)}, got {doc[key]!r}"
            raise SiteError(msg)
    return doc


def _limits(doc: Any, where: str) -> Limits:
    if doc is None:
        return Limits()
    if not isinstance(doc, dict):
        msg = f"{where}: expected a mapping of per_day, total, in_flight, count_failed"
        raise SiteError(msg)
    d = _take(doc, {"per_day": int, "total": int, "in_flight": int, "count_failed": bool}, where)
    limits = Limits(**d)
    if min(limits.per_day, limits.total, limits.in_flight) < 1:
        msg = f"{where}: every limit must be at least 1"
        raise SiteError(msg)
    return limits


def phase_from_dict(doc: Any, where: str) -> PhaseConfig:
    """One phase from its mapping in site.yaml.

    Raises:
        SiteError: unknown keys, wrong types, bad dates or shares.
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("name"), str):
        msg = f"{where}: a phase is a mapping with at least a 'name'"
        raise SiteError(msg)
    kinds: dict[str, type | tuple[type, ...]] = {
        "name": str, "split": str, "set": str, "protocol": str, "opens": (str, dt.date), "closes": (str, dt.date),
        "public": bool, "hidden": bool, "private_share": (int, float), "limits": dict, "max_upload_mb": int,
        "followahead": bool,
    }  # fmt: skip
    d = _take(doc, kinds, where)
    name = d["name"]
    if not name.replace("-", "").replace("_", "").isalnum():
        msg = f"{where}.name: '{name}' must be letters, digits, '-' or '_' (it is part of URLs)"
        raise SiteError(msg)
    share = float(d.get("private_share", 0.5))
    if not 0.0 <= share < 1.0:
        msg = f"{where}.private_share: {share} must be in [0, 1)"
        raise SiteError(msg)
    phase = PhaseConfig(
        name=name,
        split=d.get("split", "default"),
        set_name=d.get("set", "test"),
        protocol=d.get("protocol", "realim-v1"),
        opens=_when(d["opens"], f"{where}.opens") if d.get("opens") else dt.datetime.now(dt.UTC),
        closes=_when(d["closes"], f"{where}.closes") if d.get("closes") else None,
        public=d.get("public", True),
        hidden=d.get("hidden", True),
        private_share=share,
        limits=_limits(d.get("limits"), f"{where}.limits"),
        max_upload_mb=d.get("max_upload_mb", DEFAULT_UPLOAD_MB),
        followahead=d.get("followahead", True),
    )
    if phase.closes is not None and phase.closes <= phase.opens:
        msg = f"{where}: closes ({phase.closes.isoformat()}) must come after opens ({phase.opens.isoformat()})"
        raise SiteError(msg)
    return phase


def load_site_config(path: Path, *, dataset: Path | None = None) -> SiteConfig:
    """Read a site.yaml.

    Args:
        path: the file.
        dataset: overrides the file's `dataset` (the `--dataset` option of init).

    Raises:
        SiteError: unreadable, or anything in it is wrong (one line naming the key).
    """
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as err:
        msg = f"{path}: cannot be read as YAML ({err})".replace("\n", " ")
        raise SiteError(msg) from err
    if not isinstance(doc, dict):
        msg = f"{path}: expected a mapping with title, dataset, phases"
        raise SiteError(msg)
    kinds: dict[str, type | tuple[type, ...]] = {
        "title": str, "dataset": str, "phases": list, "lease_s": (int, float), "max_attempts": int, "database": str,
        "score_timeout_s": (int, float),
    }  # fmt: skip
    d = _take(doc, kinds, str(path))
    where_ds = dataset or (Path(d["dataset"]) if d.get("dataset") else None)
    if where_ds is None:
        msg = f"{path}: no 'dataset' (or pass --dataset)"
        raise SiteError(msg)
    phases = tuple(phase_from_dict(p, f"{path}: phases[{i}]") for i, p in enumerate(d.get("phases") or []))
    return site_config(where_ds, title=d.get("title"), phases=phases or None, lease_s=float(d.get("lease_s", 30.0)),
                       max_attempts=int(d.get("max_attempts", 3)), database=d.get("database"),
                       score_timeout_s=float(d.get("score_timeout_s", DEFAULT_SCORE_TIMEOUT_S)),
                       where=str(path))  # fmt: skip


def site_config(
    dataset: Path,
    *,
    title: str | None = None,
    phases: tuple[PhaseConfig, ...] | None = None,
    lease_s: float = 30.0,
    max_attempts: int = 3,
    database: str | None = None,
    score_timeout_s: float = DEFAULT_SCORE_TIMEOUT_S,
    where: str = "site",
) -> SiteConfig:
    """A site configuration; without phases, one phase `test`: the default split's test set under realim-v1.

    Raises:
        SiteError: duplicate phase names, or a lease, attempt count or scoring time limit below its minimum.
    """
    phases = phases or (PhaseConfig(name="test"),)
    names = [p.name for p in phases]
    if len(set(names)) != len(names):
        msg = f"{where}: phase names must be unique, got {names}"
        raise SiteError(msg)
    if lease_s < 1.0 or max_attempts < 1:
        msg = f"{where}: lease_s must be >= 1 s and max_attempts >= 1"
        raise SiteError(msg)
    if score_timeout_s < 1.0:
        msg = f"{where}: score_timeout_s must be >= 1 s, got {score_timeout_s}"
        raise SiteError(msg)
    return SiteConfig(title=title or "Real-IM benchmark", dataset=Path(dataset).resolve(), phases=phases,
                      lease_s=lease_s, max_attempts=max_attempts, database=database,
                      score_timeout_s=score_timeout_s)  # fmt: skip


def config_to_dict(config: SiteConfig) -> dict[str, Any]:
    """The configuration as site.yaml holds it (written by init, so a site records what it was made with)."""
    return {
        "title": config.title,
        "dataset": str(config.dataset),
        "lease_s": config.lease_s,
        "max_attempts": config.max_attempts,
        "score_timeout_s": config.score_timeout_s,
        **({"database": config.database} if config.database else {}),
        "phases": [_phase_to_dict(p) for p in config.phases],
    }


def _phase_to_dict(p: PhaseConfig) -> dict[str, Any]:
    return {
        "name": p.name, "split": p.split, "set": p.set_name, "protocol": p.protocol,
        "opens": p.opens.isoformat(), "closes": p.closes.isoformat() if p.closes else None,
        "public": p.public, "hidden": p.hidden, "private_share": p.private_share, "max_upload_mb": p.max_upload_mb,
        "followahead": p.followahead,
        "limits": {"per_day": p.limits.per_day, "total": p.limits.total, "in_flight": p.limits.in_flight,
                   "count_failed": p.limits.count_failed},
    }  # fmt: skip

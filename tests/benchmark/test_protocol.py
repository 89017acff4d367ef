import json
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

from realim.benchmark.protocol import builtin_protocols, load_protocol, protocol_from_json
from realim.errors import ProtocolError


def doc(**changes: object) -> dict[str, Any]:
    base = json.loads(resources.files("realim.benchmark").joinpath("protocols", "realim-v1.json").read_text())
    base.update(changes)
    return base


def test_shipped_protocols() -> None:
    assert builtin_protocols() == ["eth-ucy", "paper", "realim-v1"]


def test_realim_v1_horizons_use_the_correct_frames() -> None:
    p = load_protocol("realim-v1")
    frames = {h.label: h.frames for h in (*p.horizons, *p.means)}
    assert frames["0.5s"] == (1, 2) and frames["1.0s"] == (4,) and frames["1.5s"] == (6, 7)
    assert frames["2.0s"] == (9,) and frames["3.0s"] == (14,)
    assert frames["mean2s"] == tuple(range(10)) and frames["mean3s"] == tuple(range(15))
    assert p.local_map.cell_m == pytest.approx(0.2) and p.window == 30


def test_paper_protocol_keeps_the_authors_indices() -> None:
    p = load_protocol("paper")
    frames = {h.label: h.frames for h in (*p.horizons, *p.means)}
    assert frames["1.5s"] == (7, 8)  # the released eval.py's off-by-one
    assert frames["mean2s"] == tuple(range(9))  # omits 2.0 s


def test_pedestrian_protocol_at_2_5_hz() -> None:
    p = protocol_from_json(doc(name="eth-ucy", rate_hz=2.5, history=8, future=12,
                               horizons=[{"label": "fde", "seconds": 4.8}, {"label": "1.0s", "seconds": 1.0}],
                               means=[{"label": "ade", "up_to_seconds": 4.8}]))  # fmt: skip
    frames = {h.label: h.frames for h in (*p.horizons, *p.means)}
    assert frames["fde"] == (11,) and frames["1.0s"] == (1, 2) and frames["ade"] == tuple(range(12))


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"rate_hz": -5}, "rate_hz"),
        ({"history": 1}, "history"),
        ({"horizons": [{"label": "9s", "seconds": 9.0}]}, "needs future frames"),
        ({"horizons": [{"label": "x", "frames": [1], "seconds": 1.0}]}, "horizons"),
        ({"extra": 1}, "Additional properties"),
    ],
)
def test_invalid_protocols(changes: dict[str, object], match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        protocol_from_json(doc(**changes))


def test_unknown_protocol_name(tmp_path: Path) -> None:
    with pytest.raises(ProtocolError, match="not a shipped protocol"):
        load_protocol("no-such")
    (tmp_path / "p.json").write_text("{")
    with pytest.raises(ProtocolError, match="not valid JSON"):
        load_protocol(tmp_path / "p.json")


def test_protocol_hash_changes_with_content() -> None:
    assert protocol_from_json(doc()).sha256 != protocol_from_json(doc(stride=2)).sha256

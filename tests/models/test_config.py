import json
from dataclasses import replace
from pathlib import Path

import pytest

from realim.benchmark.inputs import MapVariant
from realim.errors import ModelError
from realim.models.config import builtin_configs, config_from_json, load_config


def test_shipped_configs_load_and_ablations_change_one_thing() -> None:
    names = builtin_configs()
    assert {"compact", "paper", "compact-no-collision", "compact-no-map-loss", "compact-partial-map",
            "compact-unknown-map"} <= set(names)  # fmt: skip
    compact, paper = load_config("compact"), load_config("paper")
    assert (paper.pathnet.features, paper.pathnet.mlp_width) == (32, 4096)
    assert (paper.posenet.mlp_width, paper.posenet.gru_width) == (1024, 5120)
    assert (paper.train.lr_pathnet, paper.train.epochs, paper.train.batch_size) == (1e-4, 1200, 32)
    assert paper.loss.bce_scale == 40.0 and paper.loss.map == 1.0  # the code's weights, not the paper's 2
    no_col = load_config("compact-no-collision")
    assert no_col == replace(compact, name=no_col.name, description=no_col.description,
                             loss=replace(compact.loss, collision=0.0))  # fmt: skip
    assert load_config("compact-no-map-loss").loss == replace(compact.loss, map=0.0)
    assert load_config("compact-unknown-map").map_variant is MapVariant.UNKNOWN
    assert load_config("compact-partial-map").map_variant is MapVariant.PARTIAL


def test_config_files_extend_and_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"extends": "compact", "name": "mine", "train": {"epochs": 3}}))
    mine = load_config(path)
    assert mine.train.epochs == 3 and mine.train.batch_size == load_config("compact").train.batch_size
    assert config_from_json(mine.to_json()) == mine


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ({"extends": "compact", "pathnet": {"features": 0}}, r"pathnet.features: must be > 0"),
        ({"extends": "compact", "pathnet": {"features": 8.5}}, r"pathnet.features: must be an integer"),
        ({"extends": "compact", "loss": {"collision": -1}}, r"loss.collision: must be >= 0"),
        ({"extends": "compact", "loss": {"colision": 0}}, r"loss.colision: unknown field"),
        ({"extends": "compact", "map_variant": "half"}, r"map_variant: must be one of full, partial, unknown"),
        ({"extends": "compact", "transformer": {"heads": 3}}, r"heads \(3\) must divide width \(64\)"),
        ({"extends": "nope"}, r"no model config 'nope'"),
        ({"format": "realim-model-config", "format_version": 1, "name": "x"}, r"missing field 'pathnet'"),
    ],
)
def test_bad_configs_fail_in_one_line_naming_the_field(tmp_path: Path, doc: dict[str, object], match: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ModelError, match=match):
        load_config(path)


def test_extends_cycles_and_missing_files_are_refused(tmp_path: Path) -> None:
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"extends": str(b)}))
    b.write_text(json.dumps({"extends": str(a)}))
    with pytest.raises(ModelError, match="without cycles"):
        load_config(a)
    with pytest.raises(ModelError, match="not a shipped model config"):
        load_config(tmp_path / "missing.json")

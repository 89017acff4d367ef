"""JSON Schemas shipped under schemas/ (installed as realim.schemas) and checking documents against them.

A schema may refer to another by its file name (`{"$ref": "report.schema.json"}`): references resolve against
the referring schema's `$id` among the shipped schemas (a registry of them by `$id`), never over the network.
"""

import json
from functools import cache
from importlib import resources
from typing import Any, Final

import jsonschema
from referencing import Registry, Resource
from referencing.jsonschema import DRAFT202012

_SUFFIX: Final = ".schema.json"

__all__ = ["first_schema_error", "load_schema", "schema_errors"]


@cache
def load_schema(name: str) -> dict[str, Any]:
    """The parsed schema `schemas/<name>.schema.json` (e.g. "sequence", "dataset", "split")."""
    text = resources.files("realim.schemas").joinpath(f"{name}.schema.json").read_text(encoding="utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


@cache
def _registry() -> Registry[Any]:
    """Every shipped schema by its `$id` (draft 2020-12 where a schema does not name its draft)."""
    names = sorted(p.name for p in resources.files("realim.schemas").iterdir() if p.name.endswith(_SUFFIX))
    schemas = [load_schema(n.removesuffix(_SUFFIX)) for n in names]
    return Registry().with_resources(
        (s["$id"], Resource.from_contents(s, default_specification=DRAFT202012)) for s in schemas if "$id" in s
    )


@cache
def _validator(name: str) -> jsonschema.protocols.Validator:
    schema = load_schema(name)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema, registry=_registry())


def schema_errors(document: Any, name: str) -> list[tuple[str, str]]:
    """Check a parsed document against a schema.

    Returns:
        (field, message) per violation, field as a dotted path ("time.start", "sequences[2].id"), sorted by
        field; empty when the document conforms.
    """
    out = []
    for err in _validator(name).iter_errors(document):
        field = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err.absolute_path).lstrip(".")
        out.append((field or "(top level)", err.message))
    return sorted(out)


def first_schema_error(document: Any, name: str) -> str | None:
    """The first violation as one line, "field: message (and N more)", or None when the document conforms."""
    errors = schema_errors(document, name)
    if not errors:
        return None
    field, message = errors[0]
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return f"{field}: {message}{more}"

"""The allowed import directions between realim's layers (docs/architecture.md), read from the source.

Every `import` and `from ... import` counts, lazy ones inside functions too: a lazy import is still a dependency.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# source folder -> the dotted package it installs as (pyproject's package-dir mapping)
FOLDERS = {"realim": "realim", "converters": "realim.converters", "leaderboard": "realim.leaderboard",
           "schemas": "realim.schemas"}  # fmt: skip

BASE = "base"
APPS = "apps"
# the first matching prefix names the layer; the package itself and its shared helpers are the base
LAYER_OF_PREFIX = (
    ("realim.format", "format"),
    ("realim.raw", "raw"),
    ("realim.converters", "converters"),
    ("realim.benchmark", "benchmark"),
    ("realim.sim", "sim"),
    ("realim.models", "models"),
    ("realim.viewer", "viewer"),
    ("realim.followahead", "followahead"),
    ("realim.figures", "figures"),
    ("realim.interop", "interop"),
    ("realim.leaderboard", "leaderboard"),
    ("realim.cli", APPS),
    ("realim.demo", APPS),
    ("realim.roundtrip", APPS),
    ("realim.__main__", APPS),
    ("realim", BASE),
)
ALLOWED = {
    BASE: {BASE},
    "format": {BASE, "format"},
    "raw": {BASE, "format", "raw"},
    "converters": {BASE, "format", "raw", "converters"},
    "benchmark": {BASE, "format", "benchmark"},
    "sim": {BASE, "format", "raw", "benchmark", "sim"},
    "models": {BASE, "format", "benchmark", "models"},
    # the viewer draws the follow-ahead planner's plans of a window
    "viewer": {BASE, "format", "benchmark", "followahead", "viewer"},
    # the task score: reads prediction files and sequences, the rig profile for the robot; never the simulator
    "followahead": {BASE, "format", "raw", "benchmark", "followahead"},
    "figures": {BASE, "format", "benchmark", "figures"},
    # importers and exporters of foreign data: the authors' npz needs windows, actor frames and local maps;
    # GTA-IM's cloud and map are the converters' own (converters.environment)
    "interop": {BASE, "format", "raw", "converters", "benchmark", "interop"},
    # the follow-ahead board: the worker scores every file on the task too
    "leaderboard": {BASE, "format", "benchmark", "models", "followahead", "leaderboard"},
}


def layer(module: str) -> str:
    for prefix, name in LAYER_OF_PREFIX:
        if module == prefix or module.startswith(prefix + "."):
            return name
    msg = f"{module} is in no layer"
    raise AssertionError(msg)


def modules() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            parts = parts[:-1] if parts[-1] == "__init__" else parts
            found[".".join((package, *parts))] = path
    return found


def realim_imports(module: str, path: Path) -> set[str]:
    """Every realim module that `module`'s source imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            out.add(name)
    return {n for n in out if n == "realim" or n.startswith("realim.")}


ALL = modules()


def test_every_source_module_is_in_a_layer() -> None:
    assert len(ALL) > 100
    assert {layer(m) for m in ALL} >= set(ALLOWED) - {"leaderboard"}


def violations(module: str, path: Path) -> list[str]:
    mine = layer(module)
    return sorted(f"{n} ({layer(n)})" for n in realim_imports(module, path) if layer(n) not in ALLOWED[mine])


@pytest.mark.parametrize("module", sorted(m for m in ALL if layer(m) != APPS))
def test_imports_follow_the_layers(module: str) -> None:
    wrong = violations(module, ALL[module])
    assert not wrong, f"{module} ({layer(module)}) may import only {sorted(ALLOWED[layer(module)])}, not {wrong}"


def test_simulator_and_converters_do_not_know_each_other() -> None:
    for module, path in ALL.items():
        names = realim_imports(module, path)
        if layer(module) == "sim":
            assert not any(layer(n) == "converters" for n in names), module
        if layer(module) == "converters":
            assert not any(layer(n) == "sim" for n in names), module


def test_a_reach_up_the_flow_is_caught(tmp_path: Path) -> None:
    """The checker itself: lazy, relative and aliased imports against the layers are all flagged."""
    source = tmp_path / "sequence.py"
    source.write_text(
        "import numpy\nfrom ..maps import OccupancyGrid\nfrom . import skeleton\n"
        "def f():\n    from realim.sim.synth import SynthConfig\n    import realim.converters.convert as c\n"
    )
    assert violations("realim.format.sequence", source) == [
        "realim.converters.convert (converters)",
        "realim.sim.synth (sim)",
    ]
    assert realim_imports("realim.format.sequence", source) >= {"realim.maps", "realim.format"}


def declared_all(path: Path) -> list[str] | None:
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign):
            targets, value = node.targets, node.value
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            targets, value = [node.target], node.value
        else:
            continue
        if any(isinstance(target, ast.Name) and target.id == "__all__" for target in targets):
            names = ast.literal_eval(value)
            assert isinstance(names, list | tuple)
            return [str(v) for v in names]
    return None


def defined_names(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.alias):
            names.add((node.asname or node.name).split(".")[0])
    return names


# Alembic's migration scripts are loaded by file, not imported by name
DECLARING = sorted(m for m in ALL if layer(m) != APPS and m != "realim" and ".migrations" not in m)


@pytest.mark.parametrize("module", DECLARING)
def test_every_module_declares_what_it_exports(module: str) -> None:
    """A package's `__all__` lists exactly its submodules; a module's names only things it defines or imports."""
    path = ALL[module]
    exported = declared_all(path)
    assert exported is not None, f"{module} declares no __all__"
    if path.name == "__init__.py":
        children = {p.stem for p in path.parent.glob("*.py") if p.stem != "__init__"}
        children |= {p.parent.name for p in path.parent.glob("*/__init__.py")}
        assert set(exported) == children, f"{module}.__all__ should list its modules {sorted(children)}"
    else:
        assert set(exported) <= defined_names(path), f"{module}.__all__ names what it does not define"

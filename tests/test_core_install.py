"""`pip install realim` (no extras) reads, validates and scores files: nothing on those paths needs a heavy stack."""

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner

from realim.cli import EXTRA_OF_MODULE, cli

ROOT = Path(__file__).resolve().parents[1]
# what the extras bring, by import name
HEAVY = tuple(EXTRA_OF_MODULE)
CORE = {"numpy", "scipy", "jsonschema", "click", "tqdm", "pyyaml"}

RUN_WITHOUT_HEAVY = f"""
import importlib.abc, sys
class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in {HEAVY!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, NotInstalled())
from realim.cli import cli
cli.main(args=sys.argv[1:], prog_name="realim")
"""


def realim_without_extras(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", RUN_WITHOUT_HEAVY, *args], capture_output=True, text=True, check=False)


def test_the_core_dependencies_are_numpy_level() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = {d.split(">")[0].split("=")[0].split("<")[0].split("[")[0].strip() for d in project["dependencies"]}
    assert names == CORE
    assert {"convert", "sim", "view", "models", "server", "all"} <= set(project["optional-dependencies"])


@pytest.fixture(scope="module")
def cv_file(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("core") / "cv.npz"
    result = CliRunner().invoke(cli, ["predict", "--method", "cv", "--dataset", str(sim_dataset), "-o", str(out)])
    assert result.exit_code == 0, result.output
    return out


def test_validate_info_score_and_baselines_run_without_any_extra(
    sim_dataset: Path, cv_file: Path, tmp_path: Path
) -> None:
    checks = {
        ("validate", str(sim_dataset)): "valid",
        ("info", str(sim_dataset)): "sequences",
        ("score", str(cv_file), "--dataset", str(sim_dataset)): "path (mm)",
        ("predict", "--method", "kalman", "--dataset", str(sim_dataset), "-o", str(tmp_path / "k.npz")): "kalman",
        ("splits", "list", str(sim_dataset)): "default",
    }
    for args, expected in checks.items():
        done = realim_without_extras(*args)
        assert done.returncode == 0 and expected in done.stdout, (args, done.stderr)


def test_a_command_that_needs_an_extra_names_it_in_one_line(sim_dataset: Path, tmp_path: Path) -> None:
    """The check above means something: under the same blocker, the viewer fails, saying which extra to install."""
    done = realim_without_extras("view", str(sim_dataset), "--export", str(tmp_path / "x.html"))
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip() == (
        "realim: error: this command needs the 'view' extra (No module named 'viser'); install it with: "
        "pip install 'realim[view]'"
    )
    assert list(tmp_path.iterdir()) == []


def test_every_source_folder_is_a_listed_package_and_every_data_file_is_shipped() -> None:
    """A folder or data file the wheel would silently leave out (a new subpackage, templates, migrations) fails."""
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {"realim": "realim", "realim.converters": "converters", "realim.leaderboard": "leaderboard",
               "realim.schemas": "schemas"}  # fmt: skip
    assert tool["package-dir"] == folders
    files_of: dict[str, list[Path]] = {}
    for package, folder in folders.items():
        for path in (ROOT / folder).rglob("*"):
            if path.is_file() and "__pycache__" not in path.parts:
                sub = ".".join((package, *path.parent.relative_to(ROOT / folder).parts))
                if not sub.startswith(tuple(f"{p}." for p in folders if p != package and p.startswith(package))):
                    files_of.setdefault(sub, []).append(path)
    assert set(files_of) == set(tool["packages"])
    globs = tool["package-data"]
    for package, files in files_of.items():
        data = [f for f in files if f.suffix != ".py"]
        unshipped = [f.name for f in data if not any(f.match(g) for g in globs.get(package, []))]
        assert not unshipped, f"{package}: {unshipped} are in no package-data glob"

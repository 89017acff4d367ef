import errno
import resource
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from realim import __version__
from realim.cli import RealimGroup, cli


def all_commands() -> list[str]:
    return sorted(cli.commands)


def test_version() -> None:
    result = CliRunner().invoke(cli, ["--version"])
    assert result.exit_code == 0 and __version__ in result.output


@pytest.mark.parametrize("name", all_commands())
def test_every_command_has_help_with_an_example(name: str) -> None:
    command = cli.commands[name]
    assert command.help and "Example" in command.help, f"'realim {name}' needs help text with an example"
    result = CliRunner().invoke(cli, [name, "-h"])
    assert result.exit_code == 0 and "Usage: " in result.output
    for param in command.params:
        if isinstance(param, click.Option):
            assert param.help, f"'realim {name} {param.opts[0]}' has no help"


def test_unknown_command_is_a_usage_error() -> None:
    result = CliRunner().invoke(cli, ["no-such-command"])
    assert result.exit_code == 2


def test_console_script_runs_without_traceback_on_bad_path(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "realim", "validate", str(tmp_path)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert "holds neither dataset.json nor sequence.json" in proc.stderr


def failing_group(error: BaseException) -> click.Group:
    @click.group(cls=RealimGroup)
    def group() -> None:
        """A group whose one command fails."""

    @group.command()
    def run() -> None:
        raise error

    return group


@pytest.mark.parametrize(
    ("error", "line"),
    [
        (OSError(errno.ENOSPC, "No space left on device", "/data/out.npz"),
         "realim: error: /data/out.npz: No space left on device (ENOSPC); nothing was written there"),
        (PermissionError(errno.EACCES, "Permission denied", "/srv/site"),
         "realim: error: /srv/site: Permission denied (EACCES); nothing was written there"),
        (MemoryError(), "realim: error: out of memory; free memory or give the command a smaller input"),
    ],
)  # fmt: skip
def test_system_errors_are_one_line_and_exit_2(error: BaseException, line: str) -> None:
    result = CliRunner().invoke(failing_group(error), ["run"])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and result.output.startswith(line)


def test_a_write_past_the_file_size_limit_is_one_line_and_leaves_nothing(sim_dataset: Path, tmp_path: Path) -> None:
    """A real failing write (RLIMIT_FSIZE, like a full disk): one line, exit 2, no output and no partial file."""
    out = tmp_path / "out"
    out.mkdir()

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (16 * 1024, 16 * 1024))

    cmd = [sys.executable, "-m", "realim", "predict", "--method", "cv", "--dataset", str(sim_dataset),
           "-o", str(out / "cv.npz")]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, preexec_fn=limit)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stderr.strip().count("\n") == 0
    assert "File too large (EFBIG)" in proc.stderr
    assert list(out.iterdir()) == []

import subprocess
import sys

import click
import pytest
from click.testing import CliRunner

from realim import __version__
from realim.cli import cli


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


def test_console_script_runs_without_traceback_on_bad_path(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "realim", "validate", str(tmp_path)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert "holds neither dataset.json nor sequence.json" in proc.stderr

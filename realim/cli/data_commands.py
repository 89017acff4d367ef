"""Commands over canonical data: validate, info."""

import json
import sys
from pathlib import Path

import click

from realim.cli.options import existing_path


@click.command()
@click.argument("path", type=existing_path)
@click.option("--no-checksums", is_flag=True, help="Skip sha256 verification of every file (faster).")
def validate(path: Path, no_checksums: bool) -> None:
    """Check a dataset or sequence folder: schema, checksums and every array.

    Prints one line per problem (file: field: what is wrong) and exits 2 if there is any.

    \b
    Example:
        realim validate demo/sim-im
    """
    from realim.format.validate import validate_path

    problems = validate_path(path, checksums=not no_checksums)
    for problem in problems:
        click.echo(f"realim: invalid: {problem}", err=True)
    if problems:
        click.echo(f"{path}: {len(problems)} problem(s)", err=True)
        sys.exit(2)
    click.echo(f"{path}: valid")


@click.command()
@click.argument("path", type=existing_path)
@click.option("--json", "as_json", is_flag=True, help="Print the summaries as JSON instead of a table.")
def info(path: Path, as_json: bool) -> None:
    """Summarise a dataset or sequence: duration, rates, coverage, distance walked, speeds, building extent.

    \b
    Example:
        realim info demo/sim-im
    """
    from realim.format.info import format_summaries, summaries_json, summarize

    summaries = summarize(path)
    if as_json:
        click.echo(json.dumps(summaries_json(summaries), indent=2))
    else:
        click.echo(format_summaries(summaries))


COMMANDS: list[click.Command] = [validate, info]

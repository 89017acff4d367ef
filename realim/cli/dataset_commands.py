"""`realim dataset ...`: operations on a whole dataset folder."""

from pathlib import Path

import click

from realim.cli.options import existing_path, new_path


@click.group()
def dataset() -> None:
    """Operations on a whole dataset folder.

    \b
    Example:
        realim dataset share-environments realim-demo/sim-im
    """


@dataset.command("share-environments")
@click.argument("path", type=existing_path)
@click.option("-o", "--out", type=new_path, default=None, help="Write the result here instead of replacing PATH.")
def share_environments_command(path: Path, out: Path | None) -> None:
    """Store each building's environment once (format v1.1): sequences whose map and cloud are identical copies
    refer to one environments/<id>/ folder instead.

    The dataset is validated first (checksums included); the new one is built aside, with every other file
    hard-linked, and replaces PATH (or appears at --out) only once complete and valid.

    \b
    Example:
        realim dataset share-environments demo/sim-im
    """
    from realim.format.share import share_environments

    report = share_environments(path, out=out)
    for env_id, ids in report.environments.items():
        click.echo(f"{env_id}: shared by {len(ids)} sequence(s)")
    saved_mb = report.bytes_saved / 1e6
    click.echo(f"{report.path}: {len(report.environments)} environment(s) made, {saved_mb:.1f} MB of copies removed")


COMMANDS: list[click.Command] = [dataset]

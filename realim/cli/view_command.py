"""`realim view`: the browser scene viewer (viser is imported only when the command runs)."""

from pathlib import Path

import click

from realim.cli.options import new_path
from realim.cli.protocol_commands import protocol_option, set_option, split_option


@click.command()
@click.argument("path", type=click.Path(path_type=Path))
@click.option(
    "--predictions",
    "-p",
    multiple=True,
    type=click.Path(path_type=Path),
    help="Prediction file to overlay (repeatable); needs the dataset (a dataset folder, or a sequence in one).",
)
@split_option
@set_option
@protocol_option
@click.option("--sequence", help="Sequence shown first when PATH is a dataset (default: its first).")
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to serve on.")
@click.option(
    "--port",
    default=8080,
    show_default=True,
    type=click.IntRange(0, 65535),
    help="Port to try first; if busy, the next free one is used (the URL printed says which).",
)
@click.option(
    "--max-points",
    default=3_000_000,
    show_default=True,
    type=click.IntRange(min=1),
    help="Largest cloud sent to the browser; bigger clouds keep every k-th point.",
)
@click.option(
    "--followahead",
    type=click.Path(path_type=Path),
    help="Prediction file the follow-ahead DP planner drives on for the selected window (plan drawn as arrows).",
)
@click.option(
    "--export",
    "export_out",
    type=new_path,
    help="Write a static scene instead of serving: .html (opens from disk) or .viser (viser's player).",
)
def view(path: Path, predictions: tuple[Path, ...], split: str, set_name: str, protocol: str, sequence: str | None,
         host: str, port: int, max_points: int, followahead: Path | None,
         export_out: Path | None) -> None:  # fmt: skip
    """Open a sequence or dataset in the browser: cloud, map, robot, skeleton on a timeline, forecasts.

    Prints the address to open; Ctrl-C stops the server. Prediction files are checked against the windows of
    the split's set first, like `realim score` does.

    \b
    Example:
        realim view realim-demo/sim-im -p realim-demo/cv.npz -p realim-demo/kalman.npz
        realim view realim-demo/sim-im/ha_f1_seq1 --export ha_f1_seq1.html
    """
    from realim.viewer.app import ViewerConfig, run_viewer

    config = ViewerConfig(path=path, predictions=predictions, split=split, set_name=set_name, protocol=protocol,
                          sequence=sequence, host=host, port=port, max_points=max_points,
                          followahead=followahead)  # fmt: skip
    if export_out is None:
        run_viewer(config, echo=click.echo)
        return
    from realim.viewer.export import export_scene

    size = export_scene(config, export_out)
    click.echo(f"wrote {export_out}: {size / 2**20:.1f} MiB static scene")


COMMANDS: list[click.Command] = [view]

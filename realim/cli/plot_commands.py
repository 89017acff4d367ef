"""`realim plot window|errors|dataset`: static figures for papers (matplotlib, headless; imported on use)."""

from collections.abc import Callable
from pathlib import Path

import click

from realim.cli.options import existing_path, new_path
from realim.cli.protocol_commands import FC, protocol_option, set_option, split_option

WIDTHS = ("one", "two")
width_option = click.option(
    "--width",
    type=click.Choice(WIDTHS),
    help="Paper width: one column (3.5 in) or two (7.16 in) [default: what the figure's panels need].",
)


def _out_option(default: str) -> Callable[[FC], FC]:
    """`-o/--out FIG`: .svg (the default, vector), .pdf (vector, fonts embedded) or .png (300 dpi)."""
    return click.option("-o", "--out", type=new_path, default=Path(default), show_default=True,
                        help="Figure to write: .svg, .pdf (vector) or .png (300 dpi); never overwritten.")  # fmt: skip


def _check_out(out: Path) -> None:
    """Refuse an unsupported suffix before any data is read."""
    from realim.figures.style import check_output

    check_output(out)


def _wrote(out: Path, size: int, what: str) -> None:
    click.echo(f"wrote {out}: {what}, {size / 1024:.0f} kB")


@click.group()
def plot() -> None:
    """Static figures for papers and reports: windows over maps, error curves, dataset overviews.

    \b
    Example (after `realim demo`):
        realim plot window realim-demo/sim-im -p realim-demo/cv.npz --worst 4 -o worst.svg
        realim plot errors cv.json kalman.json -o errors.pdf
        realim plot dataset realim-demo/sim-im -o dataset.svg
    """


@plot.command("window")
@click.argument("dataset_path", metavar="DATASET", type=existing_path)
@click.option("--window", "window_ids", multiple=True, help="Window id <sequence>.<start frame> (repeatable).")
@click.option("--predictions", "-p", multiple=True, type=existing_path,
              help="Prediction file whose forecast is drawn (repeatable; red shades in the order given).")  # fmt: skip
@click.option("--worst", type=click.IntRange(min=1),
              help="Also draw the N windows the first file forecasts worst, each a window apart.")  # fmt: skip
@click.option("--by", type=click.Choice(["path", "pose"]), default="path", show_default=True,
              help="Error that ranks --worst, at the protocol's last reported horizon (mean over 3 s).")  # fmt: skip
@click.option("--extent", "extent_m", type=click.FloatRange(min=0.5),
              help="Draw a crop of the global map this many metres around the person (map frame) instead of the "
              "protocol's local map (actor frame).")  # fmt: skip
@click.option("--pose", "pose_s", multiple=True, type=click.FloatRange(min=0.0),
              help="Add a 3D skeleton panel with the skeletons this many seconds ahead (repeatable, e.g. --pose 1 "
              "--pose 3).")  # fmt: skip
@split_option
@set_option
@protocol_option
@width_option
@_out_option("window.svg")
def plot_window(dataset_path: Path, window_ids: tuple[str, ...], predictions: tuple[Path, ...], worst: int | None,
                by: str, extent_m: float | None, pose_s: tuple[float, ...], split: str, set_name: str, protocol: str,
                width: str | None, out: Path) -> None:  # fmt: skip
    """Windows over their map: history green, forecasts red, truth blue, the robot and its camera's view.

    Prediction files are checked against the windows of the split's set, like `realim score` does. Several
    windows (--window repeated, or --worst N) make a grid.

    \b
    Example:
        realim plot window realim-demo/sim-im --window hc_f3_seq1.100 -p realim-demo/cv.npz --pose 1 --pose 3
    """
    _check_out(out)
    from realim.benchmark.protocol import load_protocol
    from realim.figures.style import Width, save_figure
    from realim.figures.window import RankBy, load_windows, window_figure
    from realim.format.dataset import open_dataset

    proto = load_protocol(protocol)
    views = load_windows(open_dataset(dataset_path), list(predictions), split=split, set_name=set_name,
                         protocol=proto, window_ids=window_ids, worst=worst, by=RankBy(by))  # fmt: skip
    fig = window_figure(views, proto, extent_m=extent_m, pose_s=pose_s, width=Width(width) if width else None)
    _wrote(out, save_figure(fig, out), f"{len(views)} window{'s' * (len(views) != 1)}")


@plot.command("errors")
@click.argument("records", metavar="SCORE.json...", nargs=-1, required=True, type=existing_path)
@click.option("--per-building", is_flag=True, help="Small multiples: one row of panels per building.")
@click.option("--protocol", "protocol_name",
              help="Protocol (name or file) of the records [default: the built-in one they name].")  # fmt: skip
@width_option
@_out_option("errors.svg")
def plot_errors(records: tuple[Path, ...], per_building: bool, protocol_name: str | None, width: str | None,
                out: Path) -> None:  # fmt: skip
    """Path and pose error against horizon, one line per method, 95 % intervals as bands.

    Reads the records `realim score --json` writes; they must share one protocol.

    \b
    Example:
        realim plot errors cv.json kalman.json --per-building -o errors.pdf
    """
    _check_out(out)
    from realim.benchmark.protocol import load_protocol
    from realim.figures.errors import error_figure, load_records
    from realim.figures.style import Width, save_figure

    curves = load_records(list(records), load_protocol(protocol_name) if protocol_name else None)
    fig = error_figure(curves, per_building=per_building, width=Width(width or "two"))
    _wrote(out, save_figure(fig, out), f"{len(records)} method{'s' * (len(records) != 1)}")


@plot.command("dataset")
@click.argument("dataset_path", metavar="DATASET", type=existing_path)
@protocol_option
@width_option
@_out_option("dataset.svg")
def plot_dataset(dataset_path: Path, protocol: str, width: str | None, out: Path) -> None:
    """Per building, its map with every walked path (coloured by speed); histograms of speed, turn rate, length.

    \b
    Example:
        realim plot dataset realim-demo/sim-im -o dataset.pdf
    """
    _check_out(out)
    from realim.benchmark.protocol import load_protocol
    from realim.figures.dataset import dataset_figure, load_overview
    from realim.figures.style import Width, save_figure
    from realim.format.dataset import open_dataset

    proto = load_protocol(protocol)
    panels, motion = load_overview(open_dataset(dataset_path), proto)
    fig = dataset_figure(panels, motion, proto, width=Width(width or "two"))
    _wrote(out, save_figure(fig, out), f"{len(panels)} map{'s' * (len(panels) != 1)}, {motion.track_m.size} tracks")


COMMANDS: list[click.Command] = [plot]

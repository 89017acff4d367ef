"""`realim compare`: two prediction files scored on the same windows, their differences and how sure they are."""

from pathlib import Path

import click

from realim.cli.options import existing_path, new_path
from realim.cli.protocol_commands import dataset_option, protocol_option, set_option, split_option

INTERVAL_CHOICES = ("auto", "blocks", "sequences", "windows")


@click.command()
@click.argument("a_path", metavar="A.npz", type=existing_path)
@click.argument("b_path", metavar="B.npz", type=existing_path)
@dataset_option
@split_option
@set_option
@protocol_option
@click.option(
    "--intervals",
    "interval_method",
    type=click.Choice(INTERVAL_CHOICES),
    default="auto",
    show_default=True,
    help="What the bootstrap resamples: auto (whole sequences from 20 sequences on, else blocks of windows "
    "within each sequence), blocks, sequences, or windows (as if independent: optimistic).",
)
@click.option("--rounds", type=click.IntRange(min=100), default=2000, show_default=True, help="Bootstrap resamples.")
@click.option("--json", "json_out", type=new_path, help="Also write the comparison as JSON (never overwritten).")
def compare(
    a_path: Path,
    b_path: Path,
    dataset_path: Path,
    split: str,
    set_name: str,
    protocol: str,
    interval_method: str,
    rounds: int,
    json_out: Path | None,
) -> None:
    """Compare two prediction files on the same windows: per horizon, the mean error difference A - B, its 95 %
    block-bootstrap interval and a two-sided p-value, and whether A is better, worse or not distinguishable.

    The verdict on the last line is the primary comparison's (path error at the protocol's last mean); the
    per-horizon verdicts are each at 95 % alone, and "p Holm" adjusts the p-values for testing every horizon.

    \b
    Example:
        realim compare kalman.npz cv.npz --dataset realim-demo/sim-im --split default --json kalman-vs-cv.json
    """
    from realim.benchmark.compare import compare_files, format_comparison
    from realim.benchmark.metrics import IntervalMethod
    from realim.benchmark.protocol import load_protocol
    from realim.format.dataset import open_dataset
    from realim.io import refuse_existing, save_json

    if json_out is not None:
        refuse_existing(json_out)  # before scoring, not after
    method = None if interval_method == "auto" else IntervalMethod(interval_method)
    proto = load_protocol(protocol)
    record = compare_files(a_path, b_path, open_dataset(dataset_path), split, set_name, proto, rounds=rounds,
                           interval_method=method)  # fmt: skip
    if json_out is not None:
        save_json(json_out, record)
    click.echo(format_comparison(record))


COMMANDS: list[click.Command] = [compare]

"""`realim followahead`: the follow-ahead task score of a prediction file (docs/followahead.md)."""

from pathlib import Path

import click

from realim.cli.options import existing_path, new_path
from realim.cli.protocol_commands import dataset_option, protocol_option, set_option, split_option


@click.command()
@click.argument("prediction", type=existing_path)
@dataset_option
@split_option
@set_option
@protocol_option
@click.option(
    "--rig", default="jiang2024", show_default=True, help="Rig profile (name or .yaml): base and rear camera."
)
@click.option("--json", "json_out", type=new_path, help="Also write the record as JSON (never overwritten).")
def followahead(
    prediction: Path, dataset_path: Path, split: str, set_name: str, protocol: str, rig: str, json_out: Path | None
) -> None:
    """Score a prediction file on the follow-ahead task: the robot drives ahead of the person with the
    myopic (EKF) controller, DP with this forecast and DP with the true future; the rear camera's view of
    the person is scored, laid out like the paper's Table III (Area, Tracking time, Distance).

    \b
    Example:
        realim followahead cv.npz --dataset realim-demo/sim-im --split default --json cv-followahead.json
    """
    from realim.benchmark.protocol import load_protocol
    from realim.followahead.table import format_table
    from realim.followahead.task import score_followahead
    from realim.format.dataset import open_dataset
    from realim.io import refuse_existing, save_json
    from realim.raw.rig import load_rig

    if json_out is not None:
        refuse_existing(json_out)  # before the minutes of driving, not after
    record = score_followahead(
        prediction, open_dataset(dataset_path), split, set_name, load_protocol(protocol), rig=load_rig(rig)
    )
    if json_out is not None:
        save_json(json_out, record)
    click.echo(format_table(record))


COMMANDS: list[click.Command] = [followahead]

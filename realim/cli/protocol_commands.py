"""Commands of the benchmark protocol: splits, windows, predict (baselines), score."""

from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import click

from realim.cli.options import existing_path, new_path

# SplitKind's values, spelled out so that `realim --help` need not import numpy (a test keeps them equal)
SPLIT_KINDS = ("by-sequence", "cross-building", "authors")

FC = TypeVar("FC", bound=Callable[..., object])

protocol_option = click.option(
    "--protocol", default="realim-v1", show_default=True, help="Protocol name (realim-v1, paper) or protocol file."
)
split_option = click.option(
    "--split", default="default", show_default=True, help="Split name in the dataset, or a split file."
)
set_option = click.option("--set", "set_name", default="test", show_default=True, help="Set of the split to use.")
dataset_option = click.option("--dataset", "dataset_path", type=existing_path, required=True, help="Dataset folder.")


def map_option(help_text: str, default: str | None = None) -> Callable[[FC], FC]:
    """`--map full|partial|unknown`: which local map (realim.benchmark.inputs.MapVariant) a command feeds."""
    choice = click.Choice(["full", "partial", "unknown"])
    return click.option("--map", "map_variant", type=choice, default=default, show_default=default is not None,
                        help=help_text)  # fmt: skip


@click.group()
def splits() -> None:
    """List, check and make splits of a dataset.

    \b
    Example:
        realim splits list realim-demo/sim-im
        realim splits make realim-demo/sim-im --kind cross-building --test-building hb -o xb.json
    """


@splits.command("list")
@click.argument("dataset_path", type=existing_path)
def splits_list(dataset_path: Path) -> None:
    """Print each split of a dataset with its set sizes."""
    from realim.format.dataset import open_dataset

    ds = open_dataset(dataset_path)
    for name in ds.split_names:
        split = ds.split(name)
        sets = ", ".join(f"{k} {len(v)}" for k, v in split.sets.items())
        click.echo(f"{name:<16} {sets:<32} {split.description}")


@splits.command("check")
@click.argument("dataset_path", type=existing_path)
@click.argument("split_file", type=existing_path)
def splits_check(dataset_path: Path, split_file: Path) -> None:
    """Check a split file against a dataset (schema, known sequences, disjoint sets)."""
    from realim.format.dataset import open_dataset

    split = open_dataset(dataset_path).split(str(split_file))
    click.echo(
        f"{split_file}: valid split '{split.name}' (" + ", ".join(f"{k} {len(v)}" for k, v in split.sets.items()) + ")"
    )


@splits.command("make")
@click.argument("dataset_path", type=existing_path)
@click.option(
    "--kind",
    type=click.Choice(SPLIT_KINDS),
    required=True,
    help="by-sequence (seeded shuffle), cross-building (held-out buildings), authors (Real-IM by name).",
)
@click.option(
    "--test-building", "test_buildings", multiple=True, help="Held-out building (cross-building; repeatable)."
)
@click.option("--seed", default=0, show_default=True, help="Seed of the shuffle and the validation carve.")
@click.option("--val-fraction", default=0.1, show_default=True, help="Share of training sequences held out for val.")
@click.option("-o", "--out", type=new_path, required=True, help="Split file to write (never overwritten).")
def splits_make(
    dataset_path: Path, kind: str, test_buildings: tuple[str, ...], seed: int, val_fraction: float, out: Path
) -> None:
    """Write a new split file for a dataset (the dataset itself is never modified)."""
    from realim.benchmark.splits import SplitKind, make_split
    from realim.format.dataset import open_dataset
    from realim.io import save_json

    ds = open_dataset(dataset_path)
    buildings = {e["id"]: e["building"] for e in ds.manifest["sequences"]}
    split = make_split(SplitKind(kind), buildings, test_buildings=test_buildings, seed=seed, val_fraction=val_fraction)
    save_json(out, split.to_json())
    click.echo(f"wrote {out}: " + ", ".join(f"{k} {len(v)}" for k, v in split.sets.items()))


@click.command()
@dataset_option
@split_option
@set_option
@protocol_option
@map_option("Local map variant (the paper's ablations).", default="full")
@click.option(
    "--hidden",
    is_flag=True,
    help="Only the windows a hidden-test phase scores (the protocol's `hidden` rule): no served history holds "
    "or closely brackets a scored future.",
)
@click.option("-o", "--out", type=new_path, required=True, help="Output .npz (never overwritten).")
def windows(
    dataset_path: Path, split: str, set_name: str, protocol: str, map_variant: str, hidden: bool, out: Path
) -> None:
    """Export the model inputs of a set's windows WITHOUT their futures (for a hidden-test benchmark).

    Writes window ids, histories in the map and actor frames, actor transforms and local maps. Stride-1
    windows overlap, so a later window's history holds an earlier one's future: serve a hidden test set
    with --hidden.

    \b
    Example:
        realim windows --dataset realim-demo/sim-im --split default --set test -o test-inputs.npz
        realim windows --dataset realim-demo/sim-im --set test --hidden -o hidden-inputs.npz
    """
    from realim.benchmark.hidden import dataset_record, export_hidden_inputs
    from realim.benchmark.inputs import MapVariant, WindowDataset, export_inputs
    from realim.benchmark.protocol import load_protocol
    from realim.format.dataset import open_dataset

    proto = load_protocol(protocol)
    ds = open_dataset(dataset_path)
    variant = MapVariant(map_variant)
    if hidden:
        n = export_hidden_inputs(ds, split, set_name, proto, out, map_variant=variant)
    else:
        wds = WindowDataset(ds, split, set_name, proto, map_variant=variant)
        n = export_inputs(wds, out, dataset_meta=dataset_record(ds), split=split, set_name=set_name)
    kind = "hidden-phase windows" if hidden else "windows"
    click.echo(f"wrote {out}: {n} {kind} of {split}/{set_name} under {proto.name}, futures withheld")


@click.command()
@click.option(
    "--method",
    type=click.Choice(["zero", "cv", "kalman", "oracle"]),
    help="Baseline: zero velocity, constant velocity, Kalman filter (tuned on train), or the oracle.",
)
@click.option(
    "--checkpoint",
    type=existing_path,
    help="A trained model's checkpoint (realim train), instead of --method.",
)
@dataset_option
@split_option
@set_option
@protocol_option
@map_option("With --checkpoint: feed this local map instead of the model's own (the authors' evaluation ablations).")
@click.option("-o", "--out", type=new_path, required=True, help="Prediction file to write (never overwritten).")
def predict(method: str | None, checkpoint: Path | None, dataset_path: Path, split: str, set_name: str,
            protocol: str, map_variant: str | None, out: Path) -> None:  # fmt: skip
    """Write a prediction file of a baseline or a trained model for a set of a split.

    Give exactly one of --method and --checkpoint. `oracle` writes the true futures (pipeline checks, upper
    bounds); its metadata marks it and the benchmark server refuses it.

    \b
    Example:
        realim predict --method cv --dataset realim-demo/sim-im --split default -o cv.npz
        realim predict --checkpoint pathnet-gru-compact.pt --dataset realim-demo/sim-im -o pg.npz
    """
    if (method is None) == (checkpoint is None):
        msg = "give exactly one of --method and --checkpoint"
        raise click.UsageError(msg)
    if map_variant is not None and checkpoint is None:
        msg = "--map goes with --checkpoint (baselines read no map)"
        raise click.UsageError(msg)
    from realim.benchmark.prediction import write_prediction
    from realim.benchmark.protocol import load_protocol
    from realim.format.dataset import open_dataset
    from realim.io import refuse_existing

    refuse_existing(out)  # before minutes of forecasting, not after
    proto = load_protocol(protocol)
    ds = open_dataset(dataset_path)
    if checkpoint is not None:
        from realim.benchmark.inputs import MapVariant
        from realim.models.predictor import predict_checkpoint

        variant = None if map_variant is None else MapVariant(map_variant)
        pred = predict_checkpoint(checkpoint, ds, split, set_name, proto, map_variant=variant, progress=True)
    else:
        from realim.models.baselines import predict_baseline

        pred = predict_baseline(str(method), ds, split, set_name, proto)
    write_prediction(out, pred)
    name = pred.metadata["method"]
    click.echo(f"wrote {out}: {name} forecasts of {pred.window_ids.size} windows ({split}/{set_name}, {proto.name})")


@click.command()
@click.argument("prediction", type=existing_path)
@dataset_option
@split_option
@set_option
@protocol_option
@click.option("--json", "json_out", type=new_path, help="Also write the full result as JSON (never overwritten).")
def score(
    prediction: Path, dataset_path: Path, split: str, set_name: str, protocol: str, json_out: Path | None
) -> None:
    """Validate a prediction file and score it, printing a table laid out like the paper's Table II.

    \b
    Example:
        realim score cv.npz --dataset realim-demo/sim-im --split default --json cv-score.json
    """
    from realim.benchmark.protocol import load_protocol
    from realim.benchmark.score import format_table, score_file
    from realim.format.dataset import open_dataset
    from realim.io import save_json

    proto = load_protocol(protocol)
    result = score_file(prediction, open_dataset(dataset_path), split, set_name, proto)
    if json_out is not None:
        save_json(json_out, result)
    click.echo(format_table(result))


COMMANDS: list[click.Command] = [splits, windows, predict, score]

"""Commands of the reference models: train (predict --checkpoint lives with the other predict options)."""

from pathlib import Path

import click

from realim.cli.options import existing_path
from realim.cli.protocol_commands import dataset_option, protocol_option, split_option


@click.command()
@click.option(
    "--model",
    "kind",
    type=click.Choice(["pathnet-gru", "pathnet-tr", "tr"]),
    required=True,
    help="PathNet + PoseNet (GRU), PathNet + transformer, or the transformer alone (TR).",
)
@click.option(
    "--config",
    "config_name",
    default="compact",
    show_default=True,
    help="Shipped config (compact, paper, compact-no-collision, ...) or a config file.",
)
@dataset_option
@split_option
@protocol_option
@click.option("--epochs", type=click.IntRange(min=1), help="Train this many epochs instead of the config's.")
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    help="Checkpoint to write (never overwritten unless --resume). Default: MODEL-CONFIG.pt.",
)
@click.option("--resume", is_flag=True, help="Continue the unfinished run whose checkpoint is --out.")
@click.option(
    "--pathnet",
    "pathnet_from",
    type=existing_path,
    help="Reuse the PathNet of this checkpoint, frozen; only the pose network trains.",
)
@click.option(
    "--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True, help="Where to train."
)
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.pass_context
def train(
    ctx: click.Context,
    kind: str,
    config_name: str,
    dataset_path: Path,
    split: str,
    protocol: str,
    epochs: int | None,
    out: Path | None,
    resume: bool,
    pathnet_from: Path | None,
    device: str,
    quiet: bool,
) -> None:
    """Train a reference model on the train set of a split, validating on its val set after every epoch.

    The checkpoint (weights, config, protocol, dataset hash, log) is written atomically after every epoch, so
    an interrupted run loses at most one epoch: continue it with --resume. Seeds are fixed by the config.

    \b
    Example:
        realim train --model pathnet-gru --config compact --dataset sim-im --split default --out pg.pt
        realim train --model pathnet-tr --pathnet pg.pt --dataset sim-im --split default --out ptr.pt
    """
    from dataclasses import replace

    from realim.benchmark.protocol import load_protocol
    from realim.models.config import ModelKind, load_config
    from realim.models.training import TrainRequest, train_model

    config = load_config(config_name)
    if epochs is not None:
        config = replace(config, train=replace(config.train, epochs=epochs))
    target = out or Path(f"{kind}-{config.name}.pt")
    request = TrainRequest(
        kind=ModelKind(kind),
        config=config,
        protocol=load_protocol(protocol),
        dataset=dataset_path,
        split=split,
        out=target,
        resume=resume,
        pathnet_from=pathnet_from,
        device=device,
    )
    done: list[int] = []
    try:
        ckpt = train_model(request, progress=not quiet, on_epoch=lambda c: done.append(c.epoch))
    except KeyboardInterrupt:
        state = f"holds epoch {done[-1]}" if done else ("is unchanged" if resume else "was not written")
        click.echo(f"realim: interrupted; the checkpoint {target} {state} (continue with --resume)", err=True)
        ctx.exit(130)
    last = ckpt.log[-1]
    val = f", val path {last['val_path_mm']:.1f} mm, pose {last['val_pose_mm']:.1f} mm" if "val_path_mm" in last else ""
    click.echo(f"wrote {target}: {ckpt.method}, {ckpt.epoch} epochs, train loss {last['train_loss']:.4g}{val}")


COMMANDS: list[click.Command] = [train]

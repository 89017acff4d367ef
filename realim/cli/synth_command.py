"""Commands that run the simulator: synth, and demo (the README's main job)."""

from pathlib import Path

import click

from realim.cli.options import existing_path, new_path


@click.command()
@click.option(
    "--canonical",
    "canonical_out",
    type=new_path,
    required=True,
    help="Write a canonical dataset of ground truth here (never overwritten).",
)
@click.option("--buildings", default=5, show_default=True, help="Buildings (the first five are the defaults ha..he).")
@click.option("--sequences", default=2, show_default=True, help="Sequences per building.")
@click.option("--minutes", default=4.0, show_default=True, help="Length of each sequence, minutes.")
@click.option("--actors", default=4, show_default=True, help="Actors in the pool; sequences cycle through them.")
@click.option("--seed", default=0, show_default=True, help="Master seed; the same seed gives the same bytes.")
@click.option("--rate", "rate_hz", default=30.0, show_default=True, help="Rate of the truth tracks, Hz.")
@click.option(
    "--motion",
    "motion_dir",
    type=existing_path,
    help="Folder of BVH motion capture to retarget instead of the procedural gait.",
)
@click.option("--quiet", is_flag=True, help="No progress bar.")
def synth(canonical_out: Path, buildings: int, sequences: int, minutes: float, actors: int, seed: int,
          rate_hz: float, motion_dir: Path | None, quiet: bool) -> None:  # fmt: skip
    """Simulate a Sim-IM dataset: buildings, walking actors and the follow-ahead robot.

    Writes ground-truth sequences in the canonical format, a default by-sequence split and a cross-building
    split. The dataset appears only when complete; Ctrl-C leaves nothing behind.

    \b
    Example:
        realim synth --canonical sim-im --buildings 5 --sequences 2 --minutes 4 --seed 0
    """
    from realim.sim.synth import SynthConfig, synth_canonical

    config = SynthConfig(buildings=buildings, sequences_per_building=sequences, minutes=minutes, seed=seed,
                         actors=actors, rate_hz=rate_hz, motion_dir=motion_dir)  # fmt: skip
    synth_canonical(canonical_out, config, progress=not quiet)
    click.echo(f"wrote {canonical_out}: {buildings * sequences} sequences in {buildings} buildings")


@click.command()
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=Path("realim-demo"),
    show_default=True,
    help="Folder for everything the demo writes; what an earlier run left there is reused.",
)
def demo(out: Path) -> None:
    """The main job end to end on the embedded default: simulate, validate and summarise a 5-building dataset.

    \b
    Example:
        realim demo --out realim-demo
    """
    from realim.demo import run_demo

    run_demo(out, echo=click.echo)


COMMANDS: list[click.Command] = [synth, demo]

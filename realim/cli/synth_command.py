"""Commands that run the simulator: synth, and demo (the README's main job)."""

import functools
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from realim.cli.options import existing_path, new_path

if TYPE_CHECKING:
    from realim.sim.synth import SynthConfig

# The names of realim.sim.rosout's BagFormat and Compression, spelled out so that `realim` starts without
# importing the simulator's ROS stack (tests/cli/test_synth_command.py checks they agree).
FORMATS = ("ros1", "ros2-sqlite3", "ros2-mcap", "mcap")
COMPRESSIONS = ("none", "lz4", "bz2")


@click.group()
def synth() -> None:
    """Simulate Sim-IM: buildings, walking actors and the follow-ahead robot with the rig's cameras.

    `synth canonical` writes ground truth in the canonical format; `synth raw` records the same walks as the
    paper's robot would (ROS bags + rtabmap database, truth beside them). Output appears only when complete;
    Ctrl-C leaves nothing.

    \b
    Example:
        realim synth canonical sim-im --buildings 5 --sequences 2 --minutes 4 --seed 0
        realim synth raw raw --minutes 1 --formats ros1,mcap --drop-rate 0.01
    """


def _world_options(*, buildings: int, sequences: int) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """The options of what to simulate, shared by both subcommands (their defaults differ): the command receives
    them as one `config: SynthConfig` (checked when the command runs, so a bad value is one line and exit 2)."""

    def decorate(f: Callable[..., None]) -> Callable[..., None]:
        @functools.wraps(f)
        def command(
            *, buildings: int, sequences: int, minutes: float, actors: int, seed: int, rate_hz: float, **rest: Any
        ) -> None:
            from realim.sim.synth import SynthConfig

            config = SynthConfig(
                buildings=buildings,
                sequences_per_building=sequences,
                minutes=minutes,
                seed=seed,
                actors=actors,
                rate_hz=rate_hz,
                motion_dir=rest.pop("motion_dir", None),
            )
            f(config=config, **rest)

        options = (
            click.option(
                "--buildings",
                default=buildings,
                show_default=True,
                help="Buildings (the first five are the defaults ha..he, then seeded extras).",
            ),
            click.option("--sequences", default=sequences, show_default=True, help="Sequences per building."),
            click.option("--minutes", default=4.0, show_default=True, help="Length of each sequence, minutes."),
            click.option(
                "--actors", default=4, show_default=True, help="Actors in the pool; sequences cycle through them."
            ),
            click.option("--seed", default=0, show_default=True, help="Master seed; the same seed, the same bytes."),
            click.option("--rate", "rate_hz", default=30.0, show_default=True, help="Rate of the truth tracks, Hz."),
            click.option(
                "--rig",
                default="jiang2024",
                show_default=True,
                help="Rig profile whose cameras the robot carries (name or .yaml path).",
            ),
            click.option("--quiet", is_flag=True, help="No progress bar."),
        )
        for option in reversed(options):
            command = option(command)
        return command

    return decorate


@synth.command("canonical")
@click.argument("out", type=new_path)
@_world_options(buildings=5, sequences=2)
@click.option(
    "--motion",
    "motion_dir",
    type=existing_path,
    help="Folder of BVH motion capture to retarget instead of the procedural gait.",
)
@click.option(
    "--secret-seed",
    is_flag=True,
    help="Draw the seed from the system's randomness (127 bits) instead of --seed: for a benchmark site's hidden "
    "test set, which nobody can regenerate (keep the dataset on the server).",
)
def synth_canonical_command(out: Path, config: "SynthConfig", rig: str, quiet: bool, secret_seed: bool) -> None:
    """Write a canonical ground-truth dataset to OUT.

    OUT is never overwritten. One sequence per walk (person skeleton, robot poses, cloud, map, the rig's
    cameras), `dataset.json`, a default by-sequence split and a cross-building split.

    \b
    Example:
        realim synth canonical sim-im --buildings 5 --sequences 2 --minutes 4 --seed 0
    """
    from dataclasses import replace

    from realim.raw.rig import load_rig
    from realim.sim.secret import secret_seed as draw_secret_seed
    from realim.sim.synth import synth_canonical

    if secret_seed:
        config = replace(config, seed=draw_secret_seed())
    synth_canonical(out, config, rig=load_rig(rig), progress=not quiet)
    count = config.buildings * config.sequences_per_building
    secret = " (secret seed: keep this dataset on the server only)" if secret_seed else ""
    click.echo(f"wrote {out}: {count} sequences in {config.buildings} buildings{secret}")


@synth.command("raw")
@click.argument("out", type=new_path)
@_world_options(buildings=1, sequences=1)
@click.option(
    "--formats",
    default="ros1",
    show_default=True,
    help=f"Containers, comma-separated from {', '.join(FORMATS)}.",
)
@click.option(
    "--compression",
    type=click.Choice(COMPRESSIONS),
    default="none",
    show_default=True,
    help="ROS1 bag chunk compression.",
)
@click.option("--split-mb", default=0.0, show_default=True, help="Split the ROS1 bag every N MB (0: no split).")
@click.option("--drop-rate", default=0.0, show_default=True, help="Share of image messages dropped (seq gaps).")
@click.option("--clock-offset-ms", default=0.0, show_default=True, help="Rear camera clock offset, ms.")
@click.option("--clock-drift-ppm", default=0.0, show_default=True, help="Rear camera clock drift, ppm.")
@click.option("--unindexed", is_flag=True, help="Leave the last ROS1 bag unfinished (.bag.active, no index).")
@click.option("--unclean-shutdown", is_flag=True, help="rtabmap killed: no optimised poses or map in the db.")
@click.option(
    "--rtabmap-schema",
    type=click.Choice(["0.20", "0.21", "0.22", "0.23"]),
    default=None,
    help="rtabmap release the database comes from: 0.20/0.21 (Noetic, 0.20 columns), 0.22, 0.23 "
    "[default: 0.21 with --rvl, else 0.20].",
)
@click.option(
    "--rvl/--png-depth",
    default=None,
    help="Database depth as RVL (rtabmap 0.21.10+) or 16-bit PNG [default: RVL from 0.21, PNG for 0.20].",
)
@click.option("--raw-images", is_flag=True, help="sensor_msgs/Image instead of compressed image topics.")
@click.option(
    "--keypoint-noise",
    default=0.01,
    show_default=True,
    help="Keypoint position noise, fraction of the person's image size (0: exact).",
)
@click.option("--miss-rate", default=0.03, show_default=True, help="Share of images the detector misses.")
@click.option(
    "--render-block",
    default=2,
    show_default=True,
    help="Cast the building on NxN pixel blocks (the person and keyframes per pixel).",
)
@click.option("--jobs", default=1, show_default=True, help="Processes rendering frames.")
def synth_raw_command(
    out: Path,
    config: "SynthConfig",
    rig: str,
    quiet: bool,
    formats: str,
    compression: str,
    split_mb: float,
    drop_rate: float,
    clock_offset_ms: float,
    clock_drift_ppm: float,
    unindexed: bool,
    unclean_shutdown: bool,
    rtabmap_schema: str | None,
    rvl: bool | None,
    raw_images: bool,
    keypoint_noise: float,
    miss_rate: float,
    render_block: int,
    jobs: int,
) -> None:
    """Write raw robot recordings (ROS bags + rtabmap database) to OUT.

    Per sequence a folder with the bags, the database and the truth beside them. Both RealSense cameras
    (rendered through the rig's camera models), IMU, odometry, tf and 2D keypoints, as the paper's robot
    records them, with faults on request (docs/convert.md).

    \b
    Example:
        realim synth raw raw --minutes 1 --formats ros1,mcap --drop-rate 0.01 --clock-offset-ms 30
    """
    from realim.raw.rig import load_rig
    from realim.sim.database import RtabmapRelease
    from realim.sim.keypoints import KeypointModel
    from realim.sim.recording import RawConfig, parse_formats, synth_raw
    from realim.sim.rosout import Compression

    raw_config = RawConfig(
        rig=load_rig(rig),
        formats=parse_formats(formats),
        compression=Compression(compression),
        split_mb=split_mb,
        drop_rate=drop_rate,
        clock_offset_ms=clock_offset_ms,
        clock_drift_ppm=clock_drift_ppm,
        unindexed=unindexed,
        unclean_shutdown=unclean_shutdown,
        rvl=rvl,
        rtabmap_schema=None if rtabmap_schema is None else RtabmapRelease(rtabmap_schema),
        raw_images=raw_images,
        keypoints=KeypointModel(pixel_sd_frac=keypoint_noise, miss_rate=miss_rate),
        render_block=render_block,
        workers=jobs,
    )
    synth_raw(out, config, raw_config, progress=not quiet)
    count = config.buildings * config.sequences_per_building
    click.echo(f"wrote {out}: {count} raw recordings in {config.buildings} buildings")


@click.command()
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=Path("realim-demo"),
    show_default=True,
    help="Folder for everything the demo writes; what an earlier run left there is reused.",
)
@click.option("--view/--no-view", "serve", default=False, help="End by serving the viewer (Ctrl-C stops it).")
def demo(out: Path, serve: bool) -> None:
    """The main job end to end on the embedded default.

    Simulates the default 5-building dataset, validates and summarises it, forecasts its test set with the
    baselines and the shipped PathNet+GRU weights and scores them, simulates one raw robot recording, converts
    it and checks it against its truth, then prints the viewer command (or runs it with --view).

    \b
    Example:
        realim demo --out realim-demo --view
    """
    from realim.demo import STEPS, run_demo, view_command

    files = run_demo(out, echo=click.echo)
    command = view_command(out, files)
    click.echo(f"[{STEPS}/{STEPS}] to look at it all in the browser: {command}")
    if serve:
        from realim.viewer.app import ViewerConfig, run_viewer

        run_viewer(ViewerConfig(path=out / "sim-im", predictions=tuple(files)), echo=click.echo)


COMMANDS: list[click.Command] = [synth, demo]

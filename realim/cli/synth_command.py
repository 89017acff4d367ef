"""Commands that run the simulator: synth, and demo (the README's main job)."""

from pathlib import Path

import click

from realim.cli.options import existing_path, new_path

_FORMATS = ("ros1", "ros2-sqlite3", "ros2-mcap", "mcap")


@click.command()
@click.option(
    "--canonical",
    "canonical_out",
    type=new_path,
    help="Write a canonical dataset of ground truth here (never overwritten).",
)
@click.option(
    "--raw",
    "raw_out",
    type=new_path,
    help="Write raw recordings here: ROS bags + rtabmap database per sequence, truth beside them.",
)
@click.option("--buildings", type=int, help="Buildings (the first five are the defaults ha..he) [default: 5, --raw 1].")
@click.option("--sequences", type=int, help="Sequences per building [default: 2, --raw 1].")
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
@click.option("--rig", default="jiang2024", show_default=True, help="--raw: rig profile (name or .yaml path).")
@click.option(
    "--formats",
    default="ros1",
    show_default=True,
    help=f"--raw: containers, comma-separated from {', '.join(_FORMATS)}.",
)
@click.option(
    "--compression",
    type=click.Choice(["none", "lz4", "bz2"]),
    default="none",
    show_default=True,
    help="--raw: ROS1 bag chunk compression.",
)
@click.option("--split-mb", default=0.0, show_default=True, help="--raw: split the ROS1 bag every N MB (0: no split).")
@click.option("--drop-rate", default=0.0, show_default=True, help="--raw: share of image messages dropped (seq gaps).")
@click.option("--clock-offset-ms", default=0.0, show_default=True, help="--raw: rear camera clock offset, ms.")
@click.option("--clock-drift-ppm", default=0.0, show_default=True, help="--raw: rear camera clock drift, ppm.")
@click.option("--unindexed", is_flag=True, help="--raw: leave the last ROS1 bag unfinished (.bag.active, no index).")
@click.option("--unclean-shutdown", is_flag=True, help="--raw: rtabmap killed: no optimised poses or map in the db.")
@click.option("--rvl", is_flag=True, help="--raw: database depth as RVL (rtabmap 0.21.10+) instead of PNG.")
@click.option("--raw-images", is_flag=True, help="--raw: sensor_msgs/Image instead of compressed image topics.")
@click.option(
    "--keypoint-noise",
    default=0.01,
    show_default=True,
    help="--raw: keypoint position noise, fraction of the person's image size (0: exact).",
)
@click.option("--miss-rate", default=0.03, show_default=True, help="--raw: share of images the detector misses.")
@click.option(
    "--render-block",
    default=2,
    show_default=True,
    help="--raw: cast the building on NxN pixel blocks (the person and keyframes per pixel).",
)
@click.option("--jobs", default=1, show_default=True, help="--raw: processes rendering frames.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def synth(
    canonical_out: Path | None,
    raw_out: Path | None,
    buildings: int | None,
    sequences: int | None,
    minutes: float,
    actors: int,
    seed: int,
    rate_hz: float,
    motion_dir: Path | None,
    rig: str,
    formats: str,
    compression: str,
    split_mb: float,
    drop_rate: float,
    clock_offset_ms: float,
    clock_drift_ppm: float,
    unindexed: bool,
    unclean_shutdown: bool,
    rvl: bool,
    raw_images: bool,
    keypoint_noise: float,
    miss_rate: float,
    render_block: int,
    jobs: int,
    quiet: bool,
) -> None:
    """Simulate Sim-IM: buildings, walking actors and the follow-ahead robot.

    --canonical writes ground-truth sequences in the canonical format, a default by-sequence split and a
    cross-building split. --raw records each sequence as the paper's robot would: ROS bags of both RealSense
    cameras, IMU, odometry, tf and 2D keypoints, plus an rtabmap database, with the truth beside them (and
    faults on request). Exactly one of the two. Output appears only when complete; Ctrl-C leaves nothing.

    \b
    Examples:
        realim synth --canonical sim-im --buildings 5 --sequences 2 --minutes 4 --seed 0
        realim synth --raw raw --minutes 1 --formats ros1,mcap --drop-rate 0.01 --clock-offset-ms 30
    """
    from realim.errors import SimError
    from realim.sim.synth import SynthConfig, synth_canonical

    if (canonical_out is None) == (raw_out is None):
        msg = "synth: pass exactly one of --canonical OUT and --raw OUT"
        raise SimError(msg)
    raw = raw_out is not None
    config = SynthConfig(
        buildings=buildings or (1 if raw else 5),
        sequences_per_building=sequences or (1 if raw else 2),
        minutes=minutes,
        seed=seed,
        actors=actors,
        rate_hz=rate_hz,
        motion_dir=motion_dir,
    )
    count = config.buildings * config.sequences_per_building
    if raw_out is None:
        assert canonical_out is not None
        synth_canonical(canonical_out, config, progress=not quiet)
        click.echo(f"wrote {canonical_out}: {count} sequences in {config.buildings} buildings")
        return
    from realim.raw.rig import load_rig
    from realim.sim.keypoints import KeypointModel
    from realim.sim.recording import RawConfig, parse_formats, synth_raw
    from realim.sim.rosout import Compression

    if motion_dir is not None:
        msg = "synth: --motion applies to --canonical only"
        raise SimError(msg)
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
        raw_images=raw_images,
        keypoints=KeypointModel(pixel_sd_frac=keypoint_noise, miss_rate=miss_rate),
        render_block=render_block,
        workers=jobs,
    )
    synth_raw(raw_out, config, raw_config, progress=not quiet)
    click.echo(f"wrote {raw_out}: {count} raw recordings in {config.buildings} buildings")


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

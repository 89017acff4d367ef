"""`realim import KIND ...` and `realim export KIND ...`: data realim did not make, in and out (docs/interop.md)."""

from pathlib import Path

import click

from realim.cli.options import existing_path, new_path

_POSITIVE = click.FloatRange(0.0, min_open=True)
_LICENCE_HELP = "The source's licence (e.g. 'CC BY-NC 4.0'), recorded in every manifest's provenance."


@click.group("import")
def import_group() -> None:
    """Import data realim did not make into a realim dataset.

    \b
    Example:
        realim import tracks biwi_eth.txt --time-scale 0.04 --licence "research only" -o eth
    """


@click.group("export")
def export_group() -> None:
    """Export a realim dataset for code realim did not write.

    \b
    Example:
        realim export authors realim-demo/sim-im --split default --set train -o npz/
    """


@import_group.command("tracks")
@click.argument("files", nargs=-1, required=True, type=existing_path)
@click.option("-o", "--out", type=new_path, required=True, help="Dataset folder to write (never overwritten).")
@click.option(
    "--columns",
    default="t,id,x,y",
    show_default=True,
    help="Role of each column by position: t, id, x, y, z, heading (radians), or - to ignore one (ETH/UCY: t,id,x,y).",
)
@click.option("--delimiter", default=None, help="Column separator (default: ',' for .csv, else whitespace).")
@click.option("--header-lines", type=click.IntRange(0), default=0, show_default=True, help="Lines to skip per file.")
@click.option(
    "--time-scale",
    type=_POSITIVE,
    default=1.0,
    show_default=True,
    help="Seconds per unit of the time column (frame numbers at 25 fps: 0.04).",
)
@click.option("--time-offset", type=float, default=0.0, show_default=True, help="Seconds added to every time.")
@click.option("--unit", type=click.Choice(["m", "cm", "mm"]), default="m", show_default=True, help="Unit of x, y, z.")
@click.option(
    "--root-height",
    type=float,
    default=0.9,
    show_default=True,
    help="Root (hip centre) height in metres where the file has no z column.",
)
@click.option(
    "--max-gap",
    type=_POSITIVE,
    default=None,
    help="Split a track where rows are further apart, seconds (default: 3 median steps).",
)
@click.option(
    "--min-frames",
    type=click.IntRange(2),
    default=2,
    show_default=True,
    help="Drop pieces of tracks with fewer frames.",
)
@click.option("--map", "map_yaml", type=existing_path, default=None, help="A ROS map_server YAML as the map.")
@click.option("--map-image", type=existing_path, default=None, help="A floor-plan image (PGM, PNG) as the map.")
@click.option("--resolution", type=_POSITIVE, default=None, help="With --map-image: metres per pixel.")
@click.option("--origin", type=(float, float), default=None, help="With --map-image: X Y of its lower-left corner, m.")
@click.option(
    "--free",
    type=click.Choice(["white", "black"]),
    default="white",
    show_default=True,
    help="With --map-image: the colour of free space.",
)
@click.option("--building", default=None, help="Building code of the sequences (default: the first file's stem).")
@click.option("--licence", default="unknown", show_default=True, help=_LICENCE_HELP)
def tracks_command(
    files: tuple[Path, ...], out: Path, columns: str, delimiter: str | None, header_lines: int, time_scale: float,
    time_offset: float, unit: str, root_height: float, max_gap: float | None, min_frames: int,
    map_yaml: Path | None, map_image: Path | None, resolution: float | None, origin: tuple[float, float] | None,
    free: str, building: str | None, licence: str,
) -> None:  # fmt: skip
    """Path-only trajectories (CSV or whitespace text, one row per time and track) as a dataset of robot-less,
    root-only sequences, one per track (split at gaps), sharing one map.

    \b
    Examples:
        realim import tracks eth.txt --time-scale 0.04 -o eth             (ETH/UCY: frame ped x y)
        realim import tracks mall.csv --header-lines 1 --columns id,t,x,y,z --unit mm \\
            --map-image plan.png --resolution 0.05 --origin -10 -5 -o mall
    """
    from realim.errors import FormatError
    from realim.interop.tracks import FreeColour, ImageMap, TrackOptions, import_tracks, parse_columns

    image = None
    if map_image is not None:
        if resolution is None or origin is None:
            msg = f"{map_image}: --map-image needs --resolution and --origin (the image's lower-left corner)"
            raise FormatError(msg)
        image = ImageMap(image=map_image, resolution_m=resolution, origin_xy_m=origin, free=FreeColour(free))
    options = TrackOptions(
        columns=parse_columns(columns),
        delimiter=delimiter,
        header_lines=header_lines,
        time_scale_s=time_scale,
        time_offset_s=time_offset,
        length_scale_m={"m": 1.0, "cm": 0.01, "mm": 0.001}[unit],
        root_height_m=root_height,
        max_gap_s=max_gap,
        min_frames=min_frames,
    )
    report = import_tracks(
        list(files), out, options, map_yaml=map_yaml, map_image=image, building=building, licence=licence,
        progress=True,
    )  # fmt: skip
    click.echo(
        f"{report.path}: {report.sequences} sequence(s) from {report.tracks} track(s), {report.frames} frames; "
        f"{report.dropped_pieces} piece(s) under {min_frames} frames left out"
    )


@import_group.command("gta-im")
@click.argument("folders", nargs=-1, required=True, type=existing_path)
@click.option("-o", "--out", type=new_path, required=True, help="Dataset folder to write (never overwritten).")
@click.option("--rate", type=_POSITIVE, default=30.0, show_default=True, help="Frame rate of the sequences, Hz.")
@click.option(
    "--frame-step",
    type=click.IntRange(1),
    default=10,
    show_default=True,
    help="Fuse every n-th depth frame into the cloud.",
)
@click.option("--max-depth", type=_POSITIVE, default=10.0, show_default=True, help="Farthest depth fused, metres.")
@click.option("--voxel", type=_POSITIVE, default=0.05, show_default=True, help="Voxel edge of the cloud, metres.")
@click.option("--cell", type=_POSITIVE, default=0.1, show_default=True, help="Occupancy map cell, metres.")
def gta_im_command(
    folders: tuple[Path, ...], out: Path, rate: float, frame_step: int, max_depth: float, voxel: float, cell: float
) -> None:  # fmt: skip
    """GTA-IM sequence folders (info_frames.npz, info_frames.pickle, NNNNN.jpg/.png/_id.png) as a dataset of
    robot-less sequences: joints, the cloud fused from the depth frames without the person, the map from it.

    \b
    Example:
        realim import gta-im GTA-IM/r001/2020-06-04-23-08-16 -o gta
    """
    from realim.interop.gta_im import GtaImportParams, import_gta_im

    params = GtaImportParams(rate_hz=rate, frame_step=frame_step, max_depth_m=max_depth, voxel_m=voxel, cell_m=cell)
    report = import_gta_im(list(folders), out, params, progress=True)
    click.echo(
        f"{report.path}: {report.sequences} sequence(s), {report.frames} frames, "
        f"{report.depth_frames} depth frames fused"
    )


@export_group.command("authors")
@click.argument("dataset", type=existing_path)
@click.option("-o", "--out", type=new_path, required=True, help="Folder of npz files to write (never overwritten).")
@click.option("--split", default="default", show_default=True, help="Split name in the dataset, or a split file.")
@click.option("--set", "set_name", default="train", show_default=True, help="Set of the split to export.")
@click.option(
    "--protocol",
    default="realim-v1",
    show_default=True,
    help="Protocol (5 Hz, 15 + 15 frames): its grid, actor frames and local maps.",
)
def export_authors_command(dataset: Path, out: Path, split: str, set_name: str, protocol: str) -> None:
    """The authors' preprocessed npz of a set's sequences (their dataset_gta.py loads them): per gap-free run
    of a sequence, its joints, every window in its actor frame, local maps and root heatmaps.

    \b
    Example:
        realim export authors realim-demo/sim-im --split default --set train -o authors/train
    """
    from realim.benchmark.protocol import load_protocol
    from realim.errors import FormatError
    from realim.format.dataset import open_dataset
    from realim.interop.authors import export_authors

    reader = open_dataset(dataset)
    sets = reader.split(split).sets
    if set_name not in sets:
        msg = f"{dataset}: split '{split}' has no set '{set_name}' (has {', '.join(sets)})"
        raise FormatError(msg)
    report = export_authors(reader, list(sets[set_name]), out, load_protocol(protocol), progress=True)
    skipped = f"; no window in {', '.join(report.skipped)}" if report.skipped else ""
    click.echo(f"{report.path}: {report.files} file(s), {report.windows} windows{skipped}")


@import_group.command("authors")
@click.argument("files", nargs=-1, required=True, type=existing_path)
@click.option("-o", "--out", type=new_path, required=True, help="Dataset folder to write (never overwritten).")
@click.option(
    "--extent",
    type=_POSITIVE,
    default=4.0,
    show_default=True,
    help="Half-width of the files' local maps, metres (Real-IM 4.0, GTA-IM 2.5).",
)
@click.option(
    "--rate",
    type=_POSITIVE,
    default=5.0,
    show_default=True,
    help="Frame rate, Hz, for files without realim's stamps (realim_t).",
)
@click.option("--building", default="authors", show_default=True, help="Building code of the sequences.")
@click.option("--licence", default="unknown", show_default=True, help=_LICENCE_HELP)
def import_authors_command(
    files: tuple[Path, ...], out: Path, extent: float, rate: float, building: str, licence: str
) -> None:
    """The authors' preprocessed npz files as a dataset: one sequence per file, joints in the world frame, the
    cloud from scene_points, the map a mosaic of the files' local maps.

    \b
    Example:
        realim import authors npz/*.npz --licence "see the authors' release" -o imported
    """
    from realim.interop.authors import import_authors

    path = import_authors(list(files), out, extent_m=extent, rate_hz=rate, building=building, licence=licence,
                          progress=True)  # fmt: skip
    click.echo(f"{path}: {len(files)} sequence(s)")


COMMANDS = (import_group, export_group)

"""Parameter types and option bundles shared by the commands."""

from pathlib import Path

import click

existing_path = click.Path(exists=True, path_type=Path)
new_path = click.Path(exists=False, path_type=Path)

# the converters' KEYFRAMES_PER_CAMERA, spelled out so that `realim` starts without importing the converters
keyframes_option = click.option(
    "--keyframes",
    type=click.IntRange(min=0),
    default=150,
    show_default=True,
    help="Keyframe images kept per camera for the viewer, at least 2 s apart (0: none).",
)

# the converters' MapFallback values, spelled out for the same reason
map_fallback_option = click.option(
    "--map-fallback",
    type=click.Choice(["auto", "local_grids", "cloud"]),
    default="auto",
    show_default=True,
    help="Without rtabmap's Admin.opt_map, the occupancy map from the keyframes' local grids (auto: where any "
    "keyframe has one, else rasterised from the cloud) or forced from either.",
)

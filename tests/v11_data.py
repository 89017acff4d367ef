"""Format v1.1 datasets made from a v1 Sim-IM dataset: the same sequences without robot or cloud, or sharing
environments, so tests compare each with the v1 original it came from."""

import dataclasses
import shutil
from pathlib import Path

from realim.format.dataset import dataset_writer, open_dataset
from realim.format.share import share_environments


def without_parts(src: Path, out: Path, *, robot: bool, cloud: bool, share: bool = False) -> Path:
    """A copy of dataset `src` whose sequences drop the robot track (`robot` False) and/or the cloud.

    Args:
        share: write it with the dataset writer's `share_environments` option.
    """
    ds = open_dataset(src)
    with dataset_writer(out, ds.name, share_environments=share) as builder:
        for reader in ds.sequences():
            seq = reader.load()
            builder.add(
                dataclasses.replace(seq, robot=seq.robot if robot else None, cloud=seq.cloud if cloud else None)
            )
        for name in ds.split_names:
            builder.add_split(ds.split(name))
    return out


def shared_copy(src: Path, out: Path) -> Path:
    """A copy of dataset `src` after `realim dataset share-environments` (run in place on the copy)."""
    shutil.copytree(src, out)
    share_environments(out)
    return out

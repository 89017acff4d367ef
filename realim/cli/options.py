"""Parameter types and option bundles shared by the commands."""

from pathlib import Path

import click

existing_path = click.Path(exists=True, path_type=Path)
new_path = click.Path(exists=False, path_type=Path)

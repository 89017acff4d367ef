"""Commands that run the simulator: synth."""

import click

COMMANDS: list[click.Command] = []

"""Sim-IM test data for a hidden benchmark phase, made from a secret seed.

Sim-IM is deterministic: the same seed gives the same bytes, so a dataset made from a public seed (the default
datasets use seed 0) or a small, guessable one is truth anyone can regenerate, not hidden truth. A site whose
hidden test set is simulated makes it here, from a seed of 127 random bits drawn from the operating system
(`secrets`), and keeps the dataset folder on the server only: dataset.json and each sequence.json record the
seed, as they do for every Sim-IM dataset. `realim.benchmark.hidden.regenerable_truth` tells the two apart.
"""

import secrets
from dataclasses import replace
from pathlib import Path
from typing import Final

from realim.sim.synth import SynthConfig, synth_canonical

__all__ = ["SECRET_SEED_BITS", "secret_seed", "synth_secret"]

SECRET_SEED_BITS: Final = 128  # the top bit is always set, so 127 of them are random


def secret_seed() -> int:
    """A fresh seed of 127 random bits from the operating system, at least 2**127: far above
    `realim.benchmark.hidden.MIN_SECRET_SEED`, so never taken for a small public one."""
    return secrets.randbits(SECRET_SEED_BITS) | (1 << (SECRET_SEED_BITS - 1))


def synth_secret(out: Path, config: SynthConfig | None = None, *, progress: bool = False) -> int:
    """Write a canonical Sim-IM dataset like `synth_canonical`, with a fresh secret seed in place of the config's.

    Args:
        out: the dataset folder to create (it appears only when complete).
        config: buildings, sequences, minutes, actors, rate and motion clips (its seed is replaced).
        progress: show a progress bar.

    Returns:
        The seed used: keep it with the site's secrets if the data may need remaking, never publish it.

    Raises:
        OutputExistsError: `out` exists already.
        SimError: the configuration is impossible.
    """
    seed = secret_seed()
    synth_canonical(out, replace(config or SynthConfig(), seed=seed), progress=progress)
    return seed

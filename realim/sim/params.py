"""Checks shared by the simulator's frozen parameter records."""

import math
from dataclasses import fields
from typing import Any

from realim.errors import SimError

__all__ = ["check_finite_nonnegative", "check_positive"]


def check_finite_nonnegative(params: Any) -> None:
    """Every float (or float pair) field of a dataclass must be finite and >= 0; pairs must be (low, high).

    Raises:
        SimError: naming the record, field and value.
    """
    name = type(params).__name__
    for f in fields(params):
        value = getattr(params, f.name)
        if isinstance(value, bool) or not isinstance(value, float | int | tuple):
            continue
        values = value if isinstance(value, tuple) else (value,)
        if not all(isinstance(v, float | int) and math.isfinite(v) and v >= 0 for v in values):
            msg = f"{name}.{f.name} = {value!r}: must be finite and >= 0"
            raise SimError(msg)
        if isinstance(value, tuple) and not (len(value) == 2 and value[0] <= value[1]):
            msg = f"{name}.{f.name} = {value!r}: must be a (low, high) pair with low <= high"
            raise SimError(msg)


def check_positive(params: Any, names: tuple[str, ...]) -> None:
    """The named fields (or the low ends of named pairs) must be > 0.

    Raises:
        SimError: naming the record, field and value.
    """
    for field in names:
        value = getattr(params, field)
        low = value[0] if isinstance(value, tuple) else value
        if low <= 0:
            msg = f"{type(params).__name__}.{field} = {value!r}: must be > 0"
            raise SimError(msg)

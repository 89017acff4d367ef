"""Playback over a sequence's human track: frames, time, stepping, and how far a play tick advances."""

from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.typing import NDArrayF64

__all__ = ["SPEEDS", "Timeline", "parse_speed"]

SPEEDS: Final = ("0.25x", "0.5x", "1x", "2x", "4x", "8x")


def parse_speed(label: str) -> float:
    """Playback speed of a `SPEEDS` label, e.g. "0.5x" -> 0.5."""
    return float(label.removesuffix("x"))


@dataclass(frozen=True)
class Timeline:
    """The frames of a human track, in time.

    Attributes:
        t: (N,) float64 stamps of the track's frames, seconds since the epoch, strictly increasing, N >= 1.
    """

    t: NDArrayF64

    def __post_init__(self) -> None:
        if self.t.ndim != 1 or self.t.size == 0:
            msg = f"timeline needs a non-empty (N,) stamp array, got shape {self.t.shape}"
            raise ValueError(msg)

    @property
    def frames(self) -> int:
        """Number of frames."""
        return int(self.t.size)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame, seconds."""
        return float(self.t[-1] - self.t[0])

    def clamp(self, frame: int) -> int:
        """`frame` limited to 0 .. frames - 1."""
        return int(min(max(frame, 0), self.frames - 1))

    def frame_at(self, stamp_s: float) -> int:
        """The frame nearest in time to a stamp (the first or last frame outside the track)."""
        i = int(np.searchsorted(self.t, stamp_s))
        if i <= 0:
            return 0
        if i >= self.frames:
            return self.frames - 1
        return i if self.t[i] - stamp_s < stamp_s - self.t[i - 1] else i - 1

    def step_seconds(self, frame: int, seconds: float) -> int:
        """The frame nearest to `seconds` after (or, if negative, before) a frame."""
        return self.frame_at(float(self.t[self.clamp(frame)]) + seconds)

    def advance(self, position_s: float, elapsed_s: float, speed: float, *, loop: bool) -> tuple[float, bool]:
        """Where playback is after `elapsed_s` of wall time at `speed`.

        Args:
            position_s: current playback time, seconds since the track's start.
            elapsed_s: wall time since the last tick, seconds.
            speed: playback speed (1 = real time).
            loop: start again from the beginning at the end, instead of stopping there.

        Returns:
            The new playback time (seconds since the start) and whether playback reached the end and stopped.
        """
        new = position_s + elapsed_s * speed
        if new <= self.duration_s:
            return new, False
        if loop and self.duration_s > 0:
            return new % self.duration_s, False
        return self.duration_s, True

    def elapsed(self, frame: int) -> float:
        """Seconds from the track's start to a frame."""
        return float(self.t[self.clamp(frame)] - self.t[0])

    def readout(self, frame: int) -> str:
        """The time display: "12.40 s / 60.00 s · frame 373 / 1800"."""
        f = self.clamp(frame)
        return f"{self.elapsed(f):.2f} s / {self.duration_s:.2f} s · frame {f + 1} / {self.frames}"

"""Two-camera clock sync: each camera's clock against the recorder's, from header stamps and receive times.

A message is received after its stamp by a transport latency that is never below some floor. The lower
envelope of (receive time - stamp) over time is that floor minus the camera clock's error; fitted as a line
(per-bin minima, least squares with outlier rejection), it gives each camera's offset and drift against the
recording computer. The difference of two cameras' lines maps one camera's stamps into the other's clock.

A constant difference between the two streams' latency floors cannot be told from a clock offset; the
realsense streams of one computer share a floor to about a millisecond.
"""

from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.typing import NDArrayF64, NDArrayFloat

__all__ = ["BIN_S", "IDENTITY", "ClockLine", "ClockMap", "fit_floor", "relative_clock"]

BIN_S: Final = 2.0
_MIN_BINS: Final = 3
_REJECT_MAD: Final = 4.0


@dataclass(frozen=True)
class ClockLine:
    """Latency floor of one stream over time: floor(t) = offset_s + drift * (t - t0_s).

    Attributes:
        t0_s: reference time, seconds.
        offset_s: floor at t0, seconds (receive minus stamp).
        drift: slope of the floor, seconds per second (negative when the camera clock runs fast).
        residual_s: RMS distance of the kept bin minima from the line, seconds.
        bins: bins the line was fitted to.
    """

    t0_s: float
    offset_s: float
    drift: float
    residual_s: float
    bins: int

    def at(self, t_s: NDArrayFloat) -> NDArrayF64:
        """Floor at times t, seconds."""
        return self.offset_s + self.drift * (np.asarray(t_s, dtype=np.float64) - self.t0_s)


def fit_floor(stamp_s: NDArrayFloat, recv_s: NDArrayFloat, t0_s: float, *, bin_s: float = BIN_S) -> ClockLine | None:
    """Fit the latency floor of one stream.

    Args:
        stamp_s: (N,) header stamps, seconds.
        recv_s: (N,) receive times, seconds.
        t0_s: reference time of the line.
        bin_s: the floor is the minimum latency in each bin of this length.

    Returns:
        The line, or None with fewer than three populated bins (too short to tell drift).
    """
    stamp, recv = np.asarray(stamp_s, dtype=np.float64), np.asarray(recv_s, dtype=np.float64)
    if stamp.size < _MIN_BINS:
        return None
    latency = recv - stamp
    b = np.floor((stamp - stamp.min()) / bin_s).astype(np.int64)
    order = np.lexsort((latency, b))
    first = np.flatnonzero(np.diff(b[order], prepend=-1))
    t, floor = stamp[order][first], latency[order][first]
    if t.size < _MIN_BINS:
        return None
    keep = np.ones(t.size, dtype=bool)
    for _ in range(3):  # refit without bins far above the line (a congested stretch)
        A = np.column_stack([np.ones(keep.sum()), t[keep] - t0_s])
        coef = np.linalg.lstsq(A, floor[keep], rcond=None)[0]
        resid = floor - (coef[0] + coef[1] * (t - t0_s))
        mad = float(np.median(np.abs(resid[keep] - np.median(resid[keep])))) + 1e-6
        new = np.abs(resid) <= _REJECT_MAD * 1.4826 * mad
        if new.sum() < _MIN_BINS or (new == keep).all():
            break
        keep = new
    rms = float(np.sqrt(np.mean(resid[keep] ** 2)))
    return ClockLine(t0_s=t0_s, offset_s=float(coef[0]), drift=float(coef[1]), residual_s=rms, bins=int(keep.sum()))


@dataclass(frozen=True)
class ClockMap:
    """Maps a camera's stamps into the reference camera's clock: t_ref = t + offset_s + drift * (t - t0_s).

    Attributes:
        t0_s: reference time, seconds.
        offset_s: the camera's clock behind the reference's at t0 (negative when ahead), seconds.
        drift: rate of that difference, seconds per second.
        residual_s: combined residual of the two floor fits, seconds.
    """

    t0_s: float
    offset_s: float
    drift: float
    residual_s: float

    def apply(self, t_s: NDArrayFloat) -> NDArrayF64:
        """Stamps in the reference clock, seconds."""
        t = np.asarray(t_s, dtype=np.float64)
        return t + self.offset_s + self.drift * (t - self.t0_s)


IDENTITY: Final = ClockMap(0.0, 0.0, 0.0, 0.0)


def relative_clock(camera: ClockLine, reference: ClockLine) -> ClockMap:
    """The map from one camera's clock into the reference's, from their latency floors (same t0)."""
    return ClockMap(
        t0_s=reference.t0_s,
        offset_s=camera.offset_s - reference.offset_s,
        drift=camera.drift - reference.drift,
        residual_s=float(np.hypot(camera.residual_s, reference.residual_s)),
    )

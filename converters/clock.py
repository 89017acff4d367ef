"""The rear camera's clock mapped into the front camera's, from the two camera_info streams.

The front camera (the SLAM camera, whose stamps rtabmap's keyframes carry) is the time base of the sequence.
Each camera_info stream's receive times against its stamps give that camera's latency floor
(`realim.converters.timesync.fit_floor`); the difference of the two floors maps rear stamps into the front clock.
"""

from dataclasses import dataclass

from realim.converters.stream import StampLog
from realim.converters.timesync import IDENTITY, ClockMap, fit_floor, relative_clock

__all__ = ["RearClock", "rear_clock"]


@dataclass(frozen=True)
class RearClock:
    """The clock map and what was assumed to get it.

    Attributes:
        clock: rear stamps -> front clock (the identity when it cannot be fitted).
        warnings: why the identity was taken, if it was and the front camera_info is there.
    """

    clock: ClockMap
    warnings: tuple[str, ...]


def rear_clock(rear_info: StampLog | None, front_info: StampLog | None) -> RearClock:
    """The rear camera's clock in the front camera's.

    Args:
        rear_info: stamps of the rear camera_info stream (None: not read).
        front_info: stamps of the front camera_info stream (None: the recording has none; the topic resolution
            warns about that).
    """
    if rear_info is None or front_info is None:
        return RearClock(IDENTITY, ())
    t0_s = float(front_info.stamp_ns[0]) * 1e-9
    rear, front = (fit_floor(s.stamp_ns * 1e-9, s.bag_ns * 1e-9, t0_s) for s in (rear_info, front_info))
    if rear is None or front is None:
        return RearClock(IDENTITY, ("recording too short to fit the cameras' clocks (under 3 bins); taken as one",))
    return RearClock(relative_clock(rear, front), ())

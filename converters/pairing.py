"""Pairing keypoint frames with the rear aligned depth image of the same stamp, in one pass in stamp order.

Keypoint messages arrive 40-90 ms after their image, and depth images may be dropped; a keypoint frame waits
until the stream has passed its stamp by the tolerance (a quarter of the rear frame period), then takes the
depth image nearest its stamp among those of the last two frame periods, if one lies within the tolerance.
Only a few depth messages are held at any time, so memory stays bounded whatever the recording's length.
"""

from collections import deque
from typing import Final

from realim.raw.bags import Message

__all__ = ["END_NS", "DepthPairing"]

END_NS: Final = 2**62  # a stamp after every message: settles every frame still waiting


class DepthPairing:
    """Keypoint frames waiting for their depth image, and the depth images they may still take."""

    def __init__(self, rear_rate_hz: float) -> None:
        """Pair within a quarter of the rear camera's frame period.

        Args:
            rear_rate_hz: frame rate of the rear camera, Hz.
        """
        self.period_ns = int(1e9 / rear_rate_hz)
        self.tolerance_ns = self.period_ns // 4
        self._recent: deque[Message] = deque()  # depth messages of the last frame periods
        self._waiting: deque[tuple[int, int]] = deque()  # (frame index, stamp ns) of frames whose depth may come

    def add_depth(self, depth: Message) -> None:
        """A depth message, in stamp order with the frames."""
        self._recent.append(depth)

    def add_frame(self, index: int, stamp_ns: int) -> None:
        """A keypoint frame that needs depth, by its index in the caller's list of frames."""
        self._waiting.append((index, stamp_ns))

    def settle(self, now_ns: int) -> list[tuple[int, Message]]:
        """Frames whose depth can no longer arrive, with the depth message they take (unmatched ones left out).

        Args:
            now_ns: stamp of the message the stream has reached, ns (`END_NS` at the end).

        Returns:
            (frame index, depth message) in the order the frames were added.
        """
        pairs = []
        while self._waiting and self._waiting[0][1] < now_ns - self.tolerance_ns:
            index, stamp_ns = self._waiting.popleft()
            best = min(self._recent, key=lambda d: abs(d.stamp_ns - stamp_ns), default=None)
            if best is not None and abs(best.stamp_ns - stamp_ns) <= self.tolerance_ns:
                pairs.append((index, best))
        while self._recent and self._recent[0].stamp_ns < now_ns - 2 * self.period_ns - self.tolerance_ns:
            self._recent.popleft()
        return pairs

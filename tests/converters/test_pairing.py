"""Keypoint frames paired with the rear depth image of their stamp, in stamp order, without bags."""

from realim.converters.pairing import END_NS, DepthPairing
from realim.raw.bags import Message

PERIOD_NS = 33_333_333  # 30 Hz


def depth(stamp_ns: int) -> Message:
    return Message("/cam_rear/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", stamp_ns, stamp_ns, 0, b"", 0)


def test_frames_take_the_depth_of_their_stamp_and_a_dropped_one_stays_unpaired() -> None:
    p = DepthPairing(30.0)
    assert p.tolerance_ns == PERIOD_NS // 4
    pairs = []
    # stamp order as the stream gives it: depth 0, depth 1, frame A (1), depth 2 dropped, frame B (2), depth 3,
    # frame C (3 + 5 ms: within a quarter period of depth 3)
    for event, stamp in (("d", 0), ("d", 1), ("f", 1), ("f", 2), ("d", 3), ("f", 3)):
        stamp_ns = stamp * PERIOD_NS + (5_000_000 if (event, stamp) == ("f", 3) else 0)
        pairs += p.settle(stamp_ns)
        if event == "d":
            p.add_depth(depth(stamp_ns))
        else:
            p.add_frame(stamp, stamp_ns)  # frames named by their frame number
    pairs += p.settle(END_NS)
    assert [(i, m.stamp_ns) for i, m in pairs] == [(1, PERIOD_NS), (3, 3 * PERIOD_NS)]


def test_a_frame_waits_for_a_depth_image_that_comes_after_it() -> None:
    """Keypoints and depth of one frame share a stamp; the frame may be seen first."""
    p = DepthPairing(30.0)
    p.add_frame(0, PERIOD_NS)
    assert p.settle(PERIOD_NS) == []  # not settled while its depth may still come
    p.add_depth(depth(PERIOD_NS))
    assert p.settle(PERIOD_NS + p.tolerance_ns) == []  # still within the tolerance
    assert [(i, m.stamp_ns) for i, m in p.settle(2 * PERIOD_NS)] == [(0, PERIOD_NS)]
    assert p.settle(END_NS) == []

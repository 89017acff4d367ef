import numpy as np
import pytest

from realim.viewer.timeline import SPEEDS, Timeline, parse_speed

T0 = 1_700_000_000.0


def timeline(n: int = 31, rate_hz: float = 10.0) -> Timeline:
    return Timeline(T0 + np.arange(n) / rate_hz)


def test_frames_are_found_by_nearest_time_and_clamped_at_the_ends() -> None:
    tl = timeline()
    assert tl.frames == 31 and tl.duration_s == pytest.approx(3.0)
    assert tl.frame_at(T0 + 0.14) == 1 and tl.frame_at(T0 + 0.16) == 2
    assert tl.frame_at(T0 - 5.0) == 0 and tl.frame_at(T0 + 99.0) == 30
    assert tl.clamp(-3) == 0 and tl.clamp(31) == 30


def test_steps_of_a_second_move_by_the_track_rate() -> None:
    tl = timeline()
    assert tl.step_seconds(5, 1.0) == 15 and tl.step_seconds(5, -1.0) == 0 and tl.step_seconds(29, 1.0) == 30


def test_uneven_tracks_step_by_time_not_by_frame_count() -> None:
    tl = Timeline(T0 + np.array([0.0, 0.1, 0.2, 1.0, 1.1, 2.5]))
    assert tl.step_seconds(2, 1.0) == 4  # 1.2 s is nearest to 1.1 s
    assert tl.elapsed(5) == pytest.approx(2.5)


def test_playback_advances_by_speed_and_loops_or_stops_at_the_end() -> None:
    tl = timeline()
    position, ended = tl.advance(1.0, 0.5, 2.0, loop=False)
    assert position == pytest.approx(2.0) and not ended
    position, ended = tl.advance(2.8, 0.5, 1.0, loop=False)
    assert position == pytest.approx(3.0) and ended
    position, ended = tl.advance(2.8, 0.5, 1.0, loop=True)
    assert position == pytest.approx(0.3) and not ended


def test_the_readout_names_time_and_frame() -> None:
    assert timeline().readout(12) == "1.20 s / 3.00 s · frame 13 / 31"


def test_speeds_parse_and_a_timeline_needs_frames() -> None:
    assert [parse_speed(s) for s in SPEEDS] == [0.25, 0.5, 1.0, 2.0, 4.0, 8.0]
    with pytest.raises(ValueError, match="non-empty"):
        Timeline(np.zeros(0))

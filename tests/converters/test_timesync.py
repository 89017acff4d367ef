import numpy as np
import pytest

from realim.converters.timesync import fit_floor, relative_clock


def stream(rng: np.random.Generator, t: np.ndarray, offset_s: float, drift: float) -> tuple[np.ndarray, np.ndarray]:
    """Stamps of a camera whose clock is off by offset + drift * t, received 4 ms + Exp(2 ms) after the event."""
    stamp = t + offset_s + drift * (t - t[0])
    recv = t + 0.004 + rng.exponential(0.002, t.size)
    return stamp, recv


@pytest.mark.parametrize(("offset_ms", "drift_ppm"), [(0.0, 0.0), (35.0, 75.0), (-120.0, -300.0)])
def test_relative_clock_recovers_offset_and_drift(offset_ms: float, drift_ppm: float) -> None:
    rng = np.random.default_rng(0)
    t = 1.7e9 + np.arange(0, 120, 1 / 30)
    rear = stream(rng, t, offset_ms * 1e-3, drift_ppm * 1e-6)
    front = stream(rng, t[::2], 0.0, 0.0)
    t0 = front[0][0]
    rear_line, front_line = fit_floor(*rear, t0), fit_floor(*front, t0)
    assert rear_line is not None and front_line is not None  # 120 s: 60 bins
    clock = relative_clock(rear_line, front_line)
    corrected = clock.apply(rear[0])
    assert np.abs(corrected - t).max() < 0.5e-3  # back on the true (front) clock within half a millisecond
    assert clock.offset_s == pytest.approx(-offset_ms * 1e-3, abs=0.5e-3)
    assert clock.drift == pytest.approx(-drift_ppm * 1e-6, abs=5e-6)


def test_congested_bins_are_rejected_and_short_streams_give_none() -> None:
    rng = np.random.default_rng(1)
    t = 1.7e9 + np.arange(0, 60, 1 / 30)
    stamp, recv = stream(rng, t, 0.0, 0.0)
    recv[(t - t[0] > 20) & (t - t[0] < 24)] += 0.2  # a congested stretch: every message late
    line = fit_floor(stamp, recv, t[0])
    assert line is not None and abs(line.offset_s - 0.004) < 0.5e-3 and abs(line.drift) < 2e-6
    assert line.bins < 30  # the congested bins were left out
    assert fit_floor(stamp[:10], recv[:10], t[0]) is None

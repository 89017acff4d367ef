from pathlib import Path

import numpy as np

from realim.format.dataset import open_dataset
from realim.format.info import format_summaries, summarize


def test_summary_figures_match_a_direct_computation(sim_dataset: Path) -> None:
    summaries = summarize(sim_dataset)
    assert [s.id for s in summaries] == open_dataset(sim_dataset).sequence_ids
    reader = open_dataset(sim_dataset).sequence(summaries[0].id)
    s = summaries[0]
    h = reader.human
    xy = h.joints_map[:, 17, :2].astype(np.float64)
    walked = sum(float(np.hypot(*(xy[i + 1] - xy[i]))) for i in range(len(xy) - 1))
    assert abs(s.distance_walked_m - walked) < 1e-6
    assert abs(s.duration_s - (h.t[-1] - h.t[0])) < 1e-9
    assert abs(s.human_rate_hz - 30.0) < 1e-3 and s.coverage == 1.0 and s.gaps == 0
    speeds = np.hypot(*(xy[6:] - xy[:-6]).T) / (h.t[6:] - h.t[:-6])
    assert abs(s.speed_max_m_s - speeds.max()) < 1e-9 and 0.4 < s.speed_mean_m_s < 1.8
    grid = reader.grid
    assert abs(s.free_area_m2 - grid.free.sum() * 0.05**2) < 1e-6
    assert s.cloud_points == reader.cloud.points_map.shape[0] > 10_000


def test_summary_notices_gaps(sim_dataset: Path, tmp_path: Path) -> None:
    from dataclasses import replace

    from realim.format.sequence import read_sequence, write_sequence

    seq = read_sequence(next(open_dataset(sim_dataset).sequences()).path)
    keep = np.ones(seq.human.t.size, dtype=bool)
    keep[100:130] = False  # a 1 s hole
    human = replace(seq.human, t=seq.human.t[keep], joints_map=seq.human.joints_map[keep],
                    conf=seq.human.conf[keep], interpolated=seq.human.interpolated[keep])  # fmt: skip
    out = write_sequence(replace(seq, human=human), tmp_path / "gappy")
    (s,) = summarize(out)
    assert s.gaps == 1 and abs(s.longest_gap_s - 31 / 30) < 1e-6
    assert abs(s.coverage - keep.sum() / seq.human.t.size) < 0.01
    assert "gappy" not in format_summaries([s])  # the table shows the sequence id, not the folder
    assert s.id in format_summaries([s])

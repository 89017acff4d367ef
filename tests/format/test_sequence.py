import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from realim.errors import FormatError, OutputExistsError
from realim.format.dataset import open_dataset
from realim.format.keyframes import Camera, Keyframe, read_jpeg
from realim.format.sequence import SequenceReader, read_complete_sequence, write_sequence
from realim.format.validate import validate_sequence
from realim.sim.robot import SIM_IM_RIG


def first_sequence(dataset: Path) -> Path:
    return dataset / open_dataset(dataset).manifest["sequences"][0]["path"]


def test_round_trip_is_lossless(sim_dataset: Path, tmp_path: Path) -> None:
    seq = read_complete_sequence(first_sequence(sim_dataset))
    out = write_sequence(seq, tmp_path / seq.meta.id)
    back = read_complete_sequence(out)
    assert back.meta == seq.meta
    for a, b in ((back.human.t, seq.human.t), (back.human.joints_map, seq.human.joints_map),
                 (back.human.conf, seq.human.conf), (back.human.interpolated, seq.human.interpolated),
                 (back.robot.t, seq.robot.t), (back.robot.T_map_base, seq.robot.T_map_base),
                 (back.robot.source, seq.robot.source), (back.grid.data, seq.grid.data),
                 (back.cloud.points_map, seq.cloud.points_map), (back.cloud.colors, seq.cloud.colors)):  # fmt: skip
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    assert back.grid.resolution_m == seq.grid.resolution_m and back.grid.origin_xy_m == seq.grid.origin_xy_m
    assert validate_sequence(out) == []
    # the rewritten data files are byte-identical to the originals
    src = json.loads((first_sequence(sim_dataset) / "sequence.json").read_text())["files"]
    assert json.loads((out / "sequence.json").read_text())["files"] == src


def test_simulated_sequences_record_both_cameras_as_mounted(sim_dataset: Path) -> None:
    cameras = SequenceReader(first_sequence(sim_dataset)).meta.cameras
    assert cameras == {"rear": SIM_IM_RIG.rear.mounted, "front": SIM_IM_RIG.front.mounted}
    T = cameras["rear"].T_base_optical
    assert T[2, 3] == pytest.approx(1.0) and T[:3, 2] @ [1.0, 0.0, 0.0] < -0.9  # 1 m up, looking backwards


def test_write_refuses_to_overwrite(sim_dataset: Path, tmp_path: Path) -> None:
    seq = read_complete_sequence(first_sequence(sim_dataset))
    out = write_sequence(seq, tmp_path / "s")
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(OutputExistsError, match="exists already"):
        write_sequence(seq, out)
    assert sorted(p.name for p in out.iterdir()) == before


def test_path_only_sequence_is_valid(sim_dataset: Path, tmp_path: Path) -> None:
    seq = read_complete_sequence(first_sequence(sim_dataset))
    joints = np.full_like(seq.human.joints_map, np.nan)
    joints[:, 17] = seq.human.joints_map[:, 17]
    conf = np.zeros_like(seq.human.conf)
    conf[:, 17] = 1.0
    path_only = replace(seq, meta=replace(seq.meta, joints_present=(17,)),
                        human=replace(seq.human, joints_map=joints, conf=conf))  # fmt: skip
    out = write_sequence(path_only, tmp_path / "path-only")
    assert validate_sequence(out) == []
    assert SequenceReader(out).meta.joints_present == (17,)


def jpeg(rgb: tuple[int, int, int]) -> bytes:
    ok, data = cv2.imencode(".jpg", np.full((24, 32, 3), rgb[::-1], dtype=np.uint8))
    assert ok
    return data.tobytes()


def test_keyframes_are_stored_checksummed_and_read_back(sim_dataset: Path, tmp_path: Path) -> None:
    seq = read_complete_sequence(first_sequence(sim_dataset))
    t0 = float(seq.human.t[0])
    rear_ns = round(t0 * 1e9) + 1_250_000_001  # an odd nanosecond: names keep it exactly
    frames = (Keyframe(rear_ns, Camera.REAR, jpeg((200, 0, 0))), Keyframe.at(t0 + 0.5, Camera.FRONT, jpeg((0, 0, 200))))
    out = write_sequence(replace(seq, keyframes=frames), tmp_path / "kf")
    assert validate_sequence(out) == []
    back = SequenceReader(out).keyframes
    assert [(k.camera, k.jpeg) for k in back] == [(Camera.FRONT, frames[1].jpeg), (Camera.REAR, frames[0].jpeg)]
    assert back[1].stamp_ns == rear_ns and back[1].name == frames[0].name
    assert read_jpeg(out / back[1].name)[12, 16, 0] > 150  # the viewer decodes what was stored
    # a changed keyframe byte is caught by its checksum, naming the file
    damaged = out / back[0].name
    damaged.write_bytes(damaged.read_bytes()[:-2] + b"\x00\x00")
    assert [(p.file, p.field) for p in validate_sequence(out)] == [(damaged, "sha256")]


def test_keyframes_must_be_jpeg_and_names_stay_inside(sim_dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(FormatError, match="not JPEG data"):
        Keyframe(10**18, Camera.REAR, b"\x89PNG\r\n")
    seq_dir = tmp_path / "s"
    write_sequence(read_complete_sequence(first_sequence(sim_dataset)), seq_dir)
    manifest = json.loads((seq_dir / "sequence.json").read_text())
    manifest["files"]["../../outside.txt"] = {"sha256": "0" * 64, "bytes": 1}
    (seq_dir / "sequence.json").write_text(json.dumps(manifest))
    assert any(p.field.startswith("files") for p in validate_sequence(seq_dir, checksums=False))


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match="not a realim sequence"):
        SequenceReader(tmp_path)
    (tmp_path / "sequence.json").write_text(json.dumps({"format": "realim-sequence", "format_version": 9}))
    with pytest.raises(FormatError, match="format_version 9 is not supported"):
        _ = SequenceReader(tmp_path).manifest


def test_canonical_ply_fast_path_matches_open3d(tmp_path: Path) -> None:
    import open3d as o3d

    from realim.format.sequence import PointCloud, read_cloud, write_cloud

    rng = np.random.default_rng(0)
    cloud = PointCloud(rng.normal(size=(5000, 3)).astype(np.float32), rng.integers(0, 256, (5000, 3), np.uint8))
    write_cloud(tmp_path / "c.ply", cloud)
    fast = read_cloud(tmp_path / "c.ply")
    slow = o3d.t.io.read_point_cloud(tmp_path / "c.ply")
    assert np.array_equal(fast.points_map, slow.point.positions.numpy())
    assert np.array_equal(fast.colors, slow.point.colors.numpy()) and np.array_equal(fast.colors, cloud.colors)
    ascii_cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor.from_numpy(cloud.points_map))
    o3d.t.io.write_point_cloud(tmp_path / "a.ply", ascii_cloud, write_ascii=True)  # another layout: open3d reads it
    other = read_cloud(tmp_path / "a.ply")
    assert np.allclose(other.points_map, cloud.points_map, atol=1e-5) and (other.colors == 200).all()

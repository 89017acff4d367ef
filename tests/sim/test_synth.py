"""The simulated world's guarantees, asserted on whole simulated sequences (issue: foundation, section 4)."""

import hashlib
from pathlib import Path

import numpy as np
import pytest
from shared_data import MOCAP

from realim.errors import OutputExistsError, SimError
from realim.format.dataset import open_dataset
from realim.format.sequence import Sequence, read_complete_sequence
from realim.format.skeleton import RIGID_BONES, Joint, bone_lengths
from realim.sim.building import make_building
from realim.sim.robot import SIM_IM_RIG, RobotParams
from realim.sim.synth import SynthConfig, actor_pool, building_specs, synth_canonical


def tree_digest(folder: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        h.update(str(path.relative_to(folder)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def sequences(sim_dataset: Path) -> list[Sequence]:
    return [read_complete_sequence(r.path) for r in open_dataset(sim_dataset).sequences()]


def test_same_seed_same_bytes(sim_dataset: Path, sim_config: SynthConfig, tmp_path: Path) -> None:
    again = synth_canonical(tmp_path / "again", sim_config, progress=False)
    assert tree_digest(again) == tree_digest(sim_dataset)


def test_other_seed_other_data(tmp_path: Path) -> None:
    one = SynthConfig(buildings=1, sequences_per_building=1, minutes=0.2, seed=1)
    two = SynthConfig(buildings=1, sequences_per_building=1, minutes=0.2, seed=2)
    a, b = (synth_canonical(tmp_path / str(c.seed), c, progress=False) for c in (one, two))
    ha, hb = (open_dataset(d).sequence("ha_f1_seq1").human.joints_map for d in (a, b))
    assert not np.array_equal(ha, hb)


def test_sequences_record_the_rig_profiles_cameras(sequences: list[Sequence]) -> None:
    cameras = {"rear": SIM_IM_RIG.rear.mounted, "front": SIM_IM_RIG.front.mounted}
    for seq in sequences:
        assert seq.meta.cameras == cameras, seq.meta.id
        assert seq.meta.cameras["rear"].camera.distortion == SIM_IM_RIG.rear.intrinsics.distortion
        assert seq.meta.source["simulator"]["rig_profile"] == SIM_IM_RIG.name


def test_names_are_real_im_like(sequences: list[Sequence]) -> None:
    assert [s.meta.id for s in sequences] == ["ha_f1_seq1", "ha_f1_seq2", "hb_f2_seq1", "hb_f2_seq2"]
    assert {s.meta.rig for s in sequences} == {"sim-im"}


def test_person_never_inside_an_obstacle(sequences: list[Sequence]) -> None:
    for seq in sequences:
        root_xy = seq.human.root_map[:, :2]
        assert seq.grid.free[tuple(seq.grid.cell_of(root_xy).T)].all(), seq.meta.id
        assert seq.grid.clearance_at(root_xy).min() >= 0.2, seq.meta.id


def test_no_teleports(sequences: list[Sequence]) -> None:
    for seq in sequences:
        step = np.linalg.norm(np.diff(seq.human.root_map[:, :2], axis=0), axis=1)
        assert (step / np.diff(seq.human.t)).max() <= 2.5, seq.meta.id


def test_bone_lengths_constant_per_actor(sequences: list[Sequence]) -> None:
    by_actor: dict[str, list[np.ndarray]] = {}
    for seq in sequences:
        by_actor.setdefault(seq.meta.actor, []).append(bone_lengths(seq.human.joints_map.astype(np.float64)))
    assert any(len(v) > 1 for v in by_actor.values()), "fixture should reuse an actor across sequences"
    for actor, lengths in by_actor.items():
        all_frames = np.concatenate(lengths)
        spread = all_frames.max(0) - all_frames.min(0)
        assert spread.max() < 1e-3, (actor, dict(zip(RIGID_BONES, spread.round(5), strict=True)))


def test_stance_feet_on_the_floor(sequences: list[Sequence], sim_config: SynthConfig) -> None:
    bodies = actor_pool(sim_config)
    for seq in sequences:
        body = bodies[int(seq.meta.actor.removeprefix("actor")) - 1]
        j = seq.human.joints_map.astype(np.float64)
        for ankle in (Joint.LEFT_ANKLE, Joint.RIGHT_ANKLE):
            speed = np.linalg.norm(np.diff(j[:, ankle, :2], axis=0), axis=1) / np.diff(seq.human.t)
            planted = np.flatnonzero(speed < 0.05)
            assert planted.size > 0.2 * speed.size
            assert np.abs(j[planted, ankle, 2] - body.ankle_height_m).max() <= 0.03, seq.meta.id


def test_robot_never_collides_and_keeps_the_person_in_view(sequences: list[Sequence]) -> None:
    radius = RobotParams().radius_m  # the footprint simulate_robot drives with
    for seq in sequences:
        xy = seq.robot.T_map_base[:, :2, 3]
        assert seq.grid.clearance_at(xy).min() >= radius - 0.5 * seq.grid.resolution_m, seq.meta.id
        sim = seq.meta.report["sim"]
        assert sim["person_in_rear_view_fraction"] >= 0.5, seq.meta.id
        assert sim["robot_lead_m"]["within_1.5_2.5"] >= 0.6, seq.meta.id


def test_truth_rate_and_coverage(sequences: list[Sequence]) -> None:
    for seq in sequences:
        dt = np.diff(seq.human.t)
        assert np.allclose(dt, 1 / 30, atol=1e-6) and seq.human.t[-1] - seq.human.t[0] == pytest.approx(29.9667, 1e-3)
        assert np.isfinite(seq.human.joints_map).all() and (seq.human.conf == 1).all()
        assert np.array_equal(seq.robot.t, seq.human.t)


def test_building_grid_is_the_sequence_map(sequences: list[Sequence], sim_config: SynthConfig) -> None:
    spec = building_specs(1, sim_config.seed)[0]
    building = make_building(spec.code, spec.seed, params=spec.params)
    assert np.array_equal(sequences[0].grid.data, building.grid.data)


def test_config_errors_and_no_overwrite(sim_dataset: Path, sim_config: SynthConfig, tmp_path: Path) -> None:
    with pytest.raises(SimError, match="at least 1"):
        SynthConfig(buildings=0)
    with pytest.raises(SimError, match=r"outside 0\.1\.\.120"):
        SynthConfig(minutes=0.0)
    with pytest.raises(SimError, match=r"no \.bvh files"):
        synth_canonical(tmp_path / "x", SynthConfig(buildings=1, minutes=0.2, motion_dir=tmp_path), progress=False)
    assert not (tmp_path / "x").exists()
    with pytest.raises(OutputExistsError):
        synth_canonical(sim_dataset, sim_config, progress=False)


@pytest.mark.shared_data(MOCAP)
def test_retargeted_real_motion_makes_a_valid_dataset(tmp_path: Path) -> None:
    from realim.format.validate import validate_path

    config = SynthConfig(buildings=1, sequences_per_building=1, minutes=0.3, seed=5, motion_dir=MOCAP)
    out = synth_canonical(tmp_path / "mocap", config, progress=False)
    assert validate_path(out) == []
    ds = open_dataset(out)
    seq = ds.sequence("ha_f1_seq1").load()
    assert seq.meta.source["simulator"]["gait"] == "bvh-retarget"
    lengths = bone_lengths(seq.human.joints_map.astype(np.float64))
    assert (lengths.max(0) - lengths.min(0)).max() < 1e-3
    assert {f["name"] for f in ds.manifest["source"]["motion_files"]} == {p.name for p in MOCAP.glob("*.bvh")}

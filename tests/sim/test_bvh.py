"""BVH: parsing, forward kinematics by hand, position modes, mapping to 18 joints, retargeting onto a Walk."""

from pathlib import Path

import numpy as np
import pytest
from shared_data import MOCAP as CAPTURE

from realim.errors import FormatError, SimError
from realim.format.skeleton import RIGID_BONES, ROOT, Joint, bone_lengths
from realim.sim.actor import FACE_TEMPLATE, MEAN_PROPORTIONS, mean_body, sample_actor
from realim.sim.bvh import (
    Motion,
    PositionMode,
    forward_kinematics,
    load_motion,
    parse_bvh,
    read_bvh,
    resolve_position_mode,
    retarget_walk,
)
from realim.sim.gait import GaitStyle, pose_walk
from realim.sim.gait_stats import gait_statistics, steady_walking, torso_facing_rad
from realim.sim.walker import Walk

RATE = 30.0
needs_capture = pytest.mark.shared_data(CAPTURE)

LEG = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT knee
  {
    OFFSET 0 -40 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
10 90 5 0 0 0 0 0 0
10 90 5 90 0 0 0 90 0
"""


def rot(axis: str, deg: float) -> np.ndarray:
    """Elementary rotation matrix, written out (independent of scipy)."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]  # fmt: skip


def test_forward_kinematics_matches_a_hand_computation() -> None:
    clip = parse_bvh(LEG)
    assert [j.name for j in clip.joints] == ["hips", "knee", "knee_end"]
    assert [j.parent for j in clip.joints] == [-1, 0, 1] and clip.joints[2].end_site
    positions, _ = forward_kinematics(clip)
    np.testing.assert_allclose(positions[0], [[10, 90, 5], [10, 50, 5], [10, 10, 5]], atol=1e-9)
    # Frame 1: the hips turn 90 deg about z, so the knee offset (0, -40, 0) points along +x; the knee turns
    # 90 deg about x, so the shin (0, -40, 0) points along -z (unchanged by the hips' z turn).
    np.testing.assert_allclose(positions[1], [[10, 90, 5], [50, 90, 5], [50, 90, -35]], atol=1e-9)


@pytest.mark.parametrize("order", ["Zrotation Xrotation Yrotation", "Xrotation Yrotation Zrotation",
                                   "Yrotation Zrotation Xrotation"])  # fmt: skip
def test_rotation_channels_compose_in_their_declared_order(order: str) -> None:
    text = LEG.replace("CHANNELS 3 Zrotation Xrotation Yrotation", f"CHANNELS 3 {order}")
    text = text.replace("10 90 5 90 0 0 0 90 0", "0 0 0 0 0 0 30 50 70")
    _, rotations = forward_kinematics(parse_bvh(text))
    axes = [c[0] for c in order.split()]
    expected = rot(axes[0], 30) @ rot(axes[1], 50) @ rot(axes[2], 70)
    np.testing.assert_allclose(rotations[1, 1], expected, atol=1e-12)


SIX = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT child
  {
    OFFSET 3 0 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  }
}
MOTION
Frames: 1
Frame Time: 0.04
1 2 3 0 0 0 5 0 0 0 0 0
"""


def test_position_channels_replace_or_add_to_the_offset() -> None:
    clip = parse_bvh(SIX.replace("  }\n}", "    End Site\n    {\n      OFFSET 0 1 0\n    }\n  }\n}"))
    assert resolve_position_mode(clip, PositionMode.AUTO) is PositionMode.REPLACE  # every joint has 6
    replaced, _ = forward_kinematics(clip)
    added, _ = forward_kinematics(clip, mode=PositionMode.ADD)
    np.testing.assert_allclose(replaced[0, 1], [6, 2, 3])
    np.testing.assert_allclose(added[0, 1], [9, 2, 3])
    three = parse_bvh(LEG)
    assert resolve_position_mode(three, PositionMode.AUTO) is PositionMode.ADD


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("MOTION\nFrames: 0\n", "does not start with HIERARCHY"),
        (SIX.replace("1 2 3 0 0 0 5 0 0 0 0 0", "1 2 3 0 0 0 5 0 0"), "9 values, expected 1 frames x 12 channels"),
        (SIX.replace("Zrotation Xrotation Yrotation\n  JOINT", "Zrotation Xrotation Wrotation\n  JOINT"),
         "unknown channels"),
        (SIX.replace("  }\n}\nMOTION", "  }\nMOTION"), "unbalanced braces"),
        (SIX.replace("Frame Time: 0.04", "Frame Time: 0"), "Frame Time 0.0 is not positive"),
        (SIX.replace("OFFSET 3 0 0", "OFFSET 3 zero 0"), "cannot parse BVH"),
    ],
)  # fmt: skip
def test_malformed_files_are_refused(text: str, match: str) -> None:
    with pytest.raises(FormatError, match=match):
        parse_bvh(text, source="x.bvh")


def test_read_bvh_names_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match=r"missing\.bvh: cannot read"):
        read_bvh(tmp_path / "missing.bvh")


def bandai_style_bvh(n_frames: int = 3, step_cm: float = 4.0) -> str:
    """A Y-up rig with the Bandai Namco joint names (6 channels, positions replace offsets), facing +Z,
    standing still in its rest pose and sliding along +Z."""
    # name, parent, offset (cm, parent frame; rest rotations are zero, so parent frame = world axes)
    rig = [("Hips", None, (0, 90, 0)), ("Spine", "Hips", (0, 10, 0)), ("Chest", "Spine", (0, 15, 0)),
           ("Neck", "Chest", (0, 20, 0)), ("Head", "Neck", (0, 8, 0)),
           ("UpperArm_L", "Chest", (17, 15, 0)), ("LowerArm_L", "UpperArm_L", (0, -28, 0)),
           ("Hand_L", "LowerArm_L", (0, -26, 0)), ("UpperArm_R", "Chest", (-17, 15, 0)),
           ("LowerArm_R", "UpperArm_R", (0, -28, 0)), ("Hand_R", "LowerArm_R", (0, -26, 0)),
           ("UpperLeg_L", "Hips", (10, -2, 0)), ("LowerLeg_L", "UpperLeg_L", (0, -40, 0)),
           ("Foot_L", "LowerLeg_L", (0, -41, 0)), ("UpperLeg_R", "Hips", (-10, -2, 0)),
           ("LowerLeg_R", "UpperLeg_R", (0, -40, 0)), ("Foot_R", "LowerLeg_R", (0, -41, 0))]  # fmt: skip
    children: dict[str | None, list[tuple[str, tuple[int, int, int]]]] = {}
    for name, parent, offset in rig:
        children.setdefault(parent, []).append((name, offset))
    lines = ["HIERARCHY"]
    order: list[tuple[str, tuple[int, int, int]]] = []

    def emit(name: str, offset: tuple[int, int, int], depth: int) -> None:
        pad = "  " * depth
        keyword = "ROOT" if depth == 0 else "JOINT"
        lines.extend([f"{pad}{keyword} {name}", pad + "{", f"{pad}  OFFSET {' '.join(map(str, offset))}",
                      f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"])  # fmt: skip
        order.append((name, offset))
        for child, child_offset in children.get(name, []):
            emit(child, child_offset, depth + 1)
        if name not in children:
            lines.extend([pad + "  End Site", pad + "  {", pad + "    OFFSET 0 0 0", pad + "  }"])
        lines.append(pad + "}")

    emit("Hips", (0, 90, 0), 0)
    lines += ["MOTION", f"Frames: {n_frames}", "Frame Time: 0.0333333"]
    for f in range(n_frames):
        values = [f"{x} {y + 0} {z + (f * step_cm if name == 'Hips' else 0)} 0 0 0" for name, (x, y, z) in order]
        lines.append(" ".join(values))
    return "\n".join(lines) + "\n"


def test_load_motion_maps_a_y_up_rig_to_z_up_metres(tmp_path: Path) -> None:
    path = tmp_path / "rig.bvh"
    path.write_text(bandai_style_bvh())
    motion = load_motion(path)
    assert motion.rate_hz == pytest.approx(30.0, rel=1e-5) and motion.joints_zup_m.shape == (3, 18, 3)
    j = motion.joints_zup_m
    # BVH +Z (facing) is map +x, BVH +X (the rig's left) is +y, BVH +Y (up) is +z; centimetres to metres.
    np.testing.assert_allclose(j[0, Joint.LEFT_HIP], [0.0, 0.10, 0.88], atol=1e-9)
    np.testing.assert_allclose(j[0, Joint.RIGHT_ANKLE], [0.0, -0.10, 0.07], atol=1e-9)
    np.testing.assert_allclose(j[0, Joint.LEFT_WRIST], [0.0, 0.17, 1.30 - 0.54], atol=1e-9)
    np.testing.assert_allclose(j[:, ROOT], 0.5 * (j[:, Joint.LEFT_HIP] + j[:, Joint.RIGHT_HIP]))
    np.testing.assert_allclose(j[2, ROOT, 0] - j[0, ROOT, 0], 0.08, atol=1e-9)
    # The face sits rigidly on the head joint (at 1.43 m), facing +x, its size scaled from the leg length.
    breadth = 0.81 * MEAN_PROPORTIONS["head_breadth_m"] / (MEAN_PROPORTIONS["thigh_m"] + MEAN_PROPORTIONS["shin_m"])
    head = np.array([0.0, 0.0, 1.43])
    np.testing.assert_allclose(j[0, [0, 1, 2, 3, 4]], head + FACE_TEMPLATE * breadth, atol=1e-9)


def test_load_motion_names_a_missing_joint(tmp_path: Path) -> None:
    path = tmp_path / "rig.bvh"
    path.write_text(bandai_style_bvh().replace("LowerLeg_L", "Knee_L"))
    with pytest.raises(FormatError, match="no joint 'LowerLeg_L'; pass a joint map"):
        load_motion(path)


def straight_walk(speed: float, seconds: float = 20.0, yaw: float = 0.0, head_yaw: float = 0.0) -> Walk:
    t = np.arange(round(seconds * RATE)) / RATE
    xy = speed * t[:, None] * np.array([np.cos(yaw), np.sin(yaw)])
    n = t.size
    return Walk(t, xy, np.full(n, yaw), np.full(n, head_yaw), np.zeros(n, np.uint8), RATE)


def gait_clip(speed: float = 1.2) -> Motion:
    """A walking clip made by the procedural gait (no capture needed), heading along -y."""
    body = sample_actor(np.random.default_rng(2))
    joints = pose_walk(straight_walk(speed, 12.0, yaw=-np.pi / 2), body, np.random.default_rng(0),
                       style=GaitStyle()).joints_map  # fmt: skip
    return Motion(joints, RATE, "procedural")


@pytest.mark.parametrize(("walk_speed", "yaw", "head_yaw"), [(0.9, 0.5, 0.0), (1.5, -2.0, 0.4)])
def test_retargeting_keeps_the_actor_lengths_speed_and_headings(walk_speed: float, yaw: float,
                                                                head_yaw: float) -> None:  # fmt: skip
    body = mean_body(1.85)
    walk = straight_walk(walk_speed, yaw=yaw, head_yaw=head_yaw)
    joints = retarget_walk(walk, body, [gait_clip()])
    lengths = bone_lengths(joints)
    assert np.ptp(lengths, axis=0).max() < 1e-3
    np.testing.assert_allclose(lengths[:, RIGID_BONES.index((Joint.LEFT_HIP, Joint.LEFT_KNEE))], body.thigh_m)
    np.testing.assert_allclose(lengths[:, RIGID_BONES.index((Joint.RIGHT_ELBOW, Joint.RIGHT_WRIST))],
                               body.forearm_m)  # fmt: skip
    np.testing.assert_array_equal(joints[:, ROOT], 0.5 * (joints[:, Joint.LEFT_HIP] + joints[:, Joint.RIGHT_HIP]))
    stats = gait_statistics(joints, RATE)
    assert stats.speed_mps == pytest.approx(walk_speed, rel=0.05)
    facing = torso_facing_rad(joints)
    assert np.abs(np.angle(np.exp(1j * (facing - yaw)))).max() < np.radians(5.0)
    look = joints[:, Joint.NOSE, :2] - 0.5 * (joints[:, Joint.LEFT_EAR, :2] + joints[:, Joint.RIGHT_EAR, :2])
    look_yaw = np.arctan2(look[:, 1], look[:, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (look_yaw - yaw - head_yaw))), 0.0, atol=np.radians(2.0))
    assert joints[:, [Joint.LEFT_ANKLE, Joint.RIGHT_ANKLE], 2].min() == pytest.approx(body.ankle_height_m, abs=0.01)


def test_retargeting_time_warps_the_clip_by_speed() -> None:
    clip = gait_clip(1.2)
    clip_f = gait_statistics(clip.joints_zup_m, RATE).step_frequency_hz
    body = mean_body(1.72)
    clip_leg = np.median(np.linalg.norm(clip.joints_zup_m[:, 11] - clip.joints_zup_m[:, 13], axis=1)
                         + np.linalg.norm(clip.joints_zup_m[:, 13] - clip.joints_zup_m[:, 15], axis=1))  # fmt: skip
    for speed in (0.8, 1.6):
        f = gait_statistics(retarget_walk(straight_walk(speed), body, [clip]), RATE).step_frequency_hz
        # Playback advances by distance: the scaled clip's stride (x leg ratio) is walked at the walk's speed.
        assert f == pytest.approx(clip_f * speed / 1.2 * clip_leg / body.leg_m, rel=0.03)


def test_retargeting_refuses_what_it_cannot_play() -> None:
    walk = straight_walk(1.0, 2.0)
    with pytest.raises(SimError, match="no clips"):
        retarget_walk(walk, mean_body(), [])
    standing = Motion(np.repeat(gait_clip().joints_zup_m[:1], 90, axis=0), RATE, "standing.bvh")
    with pytest.raises(SimError, match=r"standing\.bvh: too little steady walking .*never moves"):
        retarget_walk(walk, mean_body(), [standing])


@needs_capture
def test_real_capture_loads_as_a_rigid_walking_skeleton() -> None:
    path = CAPTURE / "dataset-2_walk_normal_001.bvh"
    motion = load_motion(path)
    assert motion.joints_zup_m.shape == (273, 18, 3) and motion.rate_hz == pytest.approx(30.0, rel=1e-4)
    lengths = bone_lengths(motion.joints_zup_m)
    limbs = [RIGID_BONES.index(b) for b in RIGID_BONES[:8]]
    assert np.ptp(lengths[:, limbs], axis=0).max() < 1e-3
    thigh = np.median(lengths[:, 0])
    assert 0.35 < thigh < 0.45
    steady = gait_statistics(motion.joints_zup_m[steady_walking(motion.joints_zup_m, 30.0)], 30.0)
    assert steady.speed_mps == pytest.approx(1.22, abs=0.05)  # SOURCE.md: about 1.25 m/s
    assert motion.joints_zup_m[:, [Joint.LEFT_ANKLE, Joint.RIGHT_ANKLE], 2].min() > 0.0  # above the floor
    # Reading the positions as added to the offsets doubles every bone: the wrong convention shows.
    added = load_motion(path, mode=PositionMode.ADD)
    assert np.median(bone_lengths(added.joints_zup_m)[:, 0]) == pytest.approx(2 * thigh, rel=1e-3)


@needs_capture
def test_retargeting_real_capture_onto_a_straight_walk() -> None:
    clips = [load_motion(p) for p in sorted(CAPTURE.glob("dataset-2_walk_normal_*.bvh"))]
    body = sample_actor(np.random.default_rng(4))
    for speed in (1.0, 1.4):
        joints = retarget_walk(straight_walk(speed, 30.0, yaw=0.7), body, clips)
        lengths = bone_lengths(joints)
        assert np.ptp(lengths, axis=0).max() < 1e-3
        np.testing.assert_allclose(lengths[:, RIGID_BONES.index((Joint.LEFT_KNEE, Joint.LEFT_ANKLE))], body.shin_m)
        assert gait_statistics(joints, RATE).speed_mps == pytest.approx(speed, rel=0.05)

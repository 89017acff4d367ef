"""GTA-IM in: a Sim-IM walk rendered by the simulator's ray caster into GTA-IM's released layout, then imported.

The writer's output is checked against the released layout with formulas written out here from GTA-IM's own
tools (gen_npz.py, gta_utils.read_depthmap / generate_id_map), not with the module's decoders; the import is
checked against the simulator's truth: joints, the building's mesh, the truth occupancy grid.
"""

import gzip
import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from realim.cli import cli
from realim.format.camera import PinholeCamera
from realim.format.dataset import open_dataset
from realim.format.maps import FREE, OCCUPIED, OccupancyGrid
from realim.format.skeleton import ROOT, Joint
from realim.interop.gta_im import (
    GTA_TO_REALIM,
    GtaFrameImages,
    GtaImportParams,
    decode_depth,
    import_gta_im,
    person_mask,
    rotation_of_cam_rot,
    write_gta_im,
)
from realim.sim.actor import mean_body
from realim.sim.building import Building, default_building
from realim.sim.gait import pose_walk
from realim.sim.sensors import DepthNoise, SceneRenderer, body_capsules, camera_rays
from realim.sim.walker import simulate_walk

W, H, FOV_DEG = 192, 108, 50.0  # GTA-IM's 1920 x 1080 and default field of view, at a tenth of the size
F_PX = (H / 2) / np.tan(np.radians(FOV_DEG / 2))
K = np.array([[F_PX, 0.0, W / 2], [0.0, F_PX, H / 2], [0.0, 0.0, 1.0]])
RATE_HZ, SECONDS, LAG = 5.0, 16.0, 8  # the camera follows the walk 8 frames (1.6 s) behind the person
NEAR_M, FAR_M = 0.15, 800.0
PERSON_ID, BUILDING_ID = 0x1A2B3C, 7  # an id using all three bytes of the _id.png encoding
SEQ = "2020-06-04-23-08-16"  # GTA-IM names sequences by their recording time
NO_IMAGES = 6  # this frame has no image files (the importer fuses the frames that exist)


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) T_world_cam of a camera at eye looking at target, OpenCV axes (x right, y down, z forward)."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = eye
    return T


class Truth:
    """A Sim-IM walk in building 'ha' with a following camera, and its GTA-IM folder."""

    def __init__(self, folder: Path, *, far_m: float | None = FAR_M) -> None:
        self.building = default_building("ha")
        rng = np.random.default_rng(11)
        walk = simulate_walk(self.building.grid, SECONDS + LAG / RATE_HZ, rng, rate_hz=RATE_HZ)
        body = mean_body()
        joints = pose_walk(walk, body, rng).joints_map
        self.joints = joints[LAG:]
        n = self.joints.shape[0]
        root = joints[:, ROOT]
        self.T_world_cam = np.stack([look_at(root[i] * [1, 1, 0] + [0, 0, 1.7], root[i + LAG]) for i in range(n)])
        renderer = SceneRenderer(self.building, noise=DepthNoise(sd_per_m2=0.0, edge_hole_prob=0.0))
        rays = camera_rays(PinholeCamera(W, H, F_PX, F_PX, W / 2, H / 2))
        self.depth: dict[int, np.ndarray] = {}
        self.person: dict[int, np.ndarray] = {}

        def images(i: int) -> GtaFrameImages | None:
            if i == NO_IMAGES:
                return None
            caps = body_capsules(self.joints[i], body)
            seen = renderer.render(rays, self.T_world_cam[i], caps, np.random.default_rng(i), depth_max_m=50.0)
            empty = renderer.render(rays, self.T_world_cam[i], None, np.random.default_rng(i), depth_max_m=50.0)
            person = seen.depth_true_m < empty.depth_true_m
            ids = np.where(np.isfinite(seen.depth_true_m), BUILDING_ID, 0).astype(np.uint32)
            ids[person] = PERSON_ID
            self.depth[i], self.person[i] = seen.depth_true_m, person
            return GtaFrameImages(rgb=seen.rgb, depth_m=seen.depth_true_m, ids=ids)

        self.folder = write_gta_im(
            folder, self.joints, self.T_world_cam, K, images, near_m=NEAR_M, far_m=far_m, fov_deg=FOV_DEG
        )


@pytest.fixture(scope="module")
def truth(tmp_path_factory: pytest.TempPathFactory) -> Truth:
    return Truth(tmp_path_factory.mktemp("gta") / SEQ)


PARAMS = GtaImportParams(rate_hz=RATE_HZ, frame_step=2, decimation=1, voxel_m=0.03, cell_m=0.1)


@pytest.fixture(scope="module")
def imported(truth: Truth, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("imported") / "gta"
    import_gta_im([truth.folder], out, PARAMS)
    return out


def test_the_writer_reproduces_the_released_layout(truth: Truth) -> None:
    n = truth.joints.shape[0]
    names = sorted(p.name for p in truth.folder.iterdir())
    expected = {f"{i:05d}{s}" for i in range(n) if i != NO_IMAGES for s in (".jpg", ".png", "_id.png")}
    assert set(names) == expected | {"info_frames.npz", "info_frames.pickle"}
    with np.load(truth.folder / "info_frames.npz") as z:
        assert sorted(z.files) == sorted(
            ["joints_2d", "joints_3d_cam", "joints_3d_world", "world2cam_trans", "intrinsics"]
        )
        shapes = {k: z[k].shape for k in z.files}
        assert all(z[k].dtype == np.float64 for k in z.files)
        a = {k: z[k] for k in z.files}
    assert shapes == {"joints_2d": (n, 21, 2), "joints_3d_cam": (n, 21, 3), "joints_3d_world": (n, 21, 3),
                      "world2cam_trans": (n, 4, 4), "intrinsics": (n, 3, 3)}  # fmt: skip
    # row-vector convention, as gen_npz.py builds it: world2cam_trans = inv(cam_extr.T)
    assert np.allclose(a["world2cam_trans"], np.linalg.inv(truth.T_world_cam.transpose(0, 2, 1)))
    world_h = np.concatenate([a["joints_3d_world"], np.ones((n, 21, 1))], axis=-1)
    assert np.allclose((world_h @ a["world2cam_trans"])[..., :3], a["joints_3d_cam"], atol=1e-9)
    assert np.all(a["world2cam_trans"][:, :3, 3] == 0.0)  # the translation sits in the last row
    for g, r in GTA_TO_REALIM.items():
        assert np.array_equal(a["joints_3d_world"][:, g], truth.joints[:, r])
    uv = a["joints_3d_cam"] @ K.T
    assert np.allclose(a["joints_2d"], uv[..., :2] / uv[..., 2:])
    assert np.allclose(a["intrinsics"], K) and K[0, 0] == pytest.approx(54 / np.tan(np.radians(25)))
    frames = pickle.loads((truth.folder / "info_frames.pickle").read_bytes())
    assert len(frames) == n and {"head", "spine4", "cam_pos", "cam_rot", "cam_near_clip", "cam_far_clip",
                                 "cam_field_of_view"} <= set(frames[0])  # fmt: skip
    for i in (0, n // 2, n - 1):  # gen_npz.py's extrinsic from cam_rot (degrees) and cam_pos
        assert np.allclose(rotation_of_cam_rot(np.array(frames[i]["cam_rot"])), truth.T_world_cam[i, :3, :3])
        assert np.allclose(frames[i]["cam_pos"], truth.T_world_cam[i, :3, 3])


def test_depth_and_id_pngs_decode_with_gta_ims_own_formulas(truth: Truth) -> None:
    i = 3
    bgr = cv2.imread(str(truth.folder / f"{i:05d}.png"))  # gta_utils.read_depthmap, written out
    assert bgr is not None
    assert bgr.shape == (H, W, 3) and bgr.dtype == np.uint8
    v = np.concatenate([bgr, np.zeros_like(bgr[..., :1])], axis=2).view(np.uint32)[..., 0].astype(float)
    with np.errstate(divide="ignore"):
        depth = NEAR_M * FAR_M / (NEAR_M + 0.05 * 1000 / v * (FAR_M - NEAR_M))
    z = truth.depth[i]
    seen = np.isfinite(z)
    assert np.all(v[~seen] == 0) and np.all(v[seen] > 0)
    err_m = np.abs(depth[seen] - z[seen])
    assert err_m.max() < 1.01 * NEAR_M / 100  # the rounding of v: z ~ near v / 50 inside the far clip
    ids = cv2.imread(str(truth.folder / f"{i:05d}_id.png"), cv2.IMREAD_UNCHANGED)  # gta_utils.generate_id_map
    assert ids is not None
    ids = np.concatenate([ids, np.zeros_like(ids[..., :1])], axis=2).view(np.uint32)[..., 0]
    assert np.array_equal(ids == PERSON_ID, truth.person[i]) and truth.person[i].sum() > 50


def test_the_person_is_the_id_at_its_visible_joints() -> None:
    ids = np.full((40, 60), BUILDING_ID, dtype=np.uint32)
    ids[10:30, 20:30] = PERSON_ID
    depth = np.where(ids == PERSON_ID, 2.0, 5.0).astype(np.float32)
    uv = np.array([[25.0, 12.0], [24.0, 20.0], [26.0, 28.0], [45.0, 20.0]])  # three on the body, one off it
    z_m = np.array([2.05, 1.9, 2.1, 2.0])  # the fourth is behind the wall at its pixel
    mask = person_mask(ids, uv, z_m, depth)
    assert mask[10:30, 20:30].all() and mask.sum() == 22 * 12  # the person, dilated by a pixel
    behind = np.where(ids == PERSON_ID, 1.0, 5.0).astype(np.float32)  # something nearer covers the person
    assert not person_mask(ids, uv, z_m, behind).any()


def test_import_recovers_the_joints_exactly(truth: Truth, imported: Path) -> None:
    seq = open_dataset(imported).sequence(SEQ)
    meta = seq.meta
    present = sorted(int(j) for j in GTA_TO_REALIM.values())
    assert list(meta.joints_present) == present
    assert meta.source["licence"] == "CC BY-NC 4.0" and meta.source["kind"] == "gta-im"
    human = seq.human
    assert np.array_equal(human.joints_map[:, present], truth.joints[:, present].astype(np.float32))
    assert np.isnan(human.joints_map[:, : Joint.LEFT_SHOULDER]).all()
    assert np.all(human.conf[:, present] == 1) and np.all(human.conf[:, : Joint.LEFT_SHOULDER] == 0)
    assert np.allclose(np.diff(human.t), 1 / RATE_HZ)
    assert not seq.has_robot


def mesh_distance_m(building: Building, points_m: np.ndarray) -> np.ndarray:
    """(P,) distance of each point to the building's mesh, metres."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor.from_numpy(np.asarray(building.mesh.vertices, np.float32)),
        o3d.core.Tensor.from_numpy(np.asarray(building.mesh.faces, np.uint32)),
    )
    return np.asarray(scene.compute_distance(o3d.core.Tensor.from_numpy(points_m.astype(np.float32))).numpy())


def distance_to_truth_m(grid: OccupancyGrid, true: OccupancyGrid, value: int) -> np.ndarray:
    """For each cell of `grid` holding `value`: the distance from its centre to a truth cell holding it, m."""
    rows, cols = np.nonzero(grid.data == value)
    xy = np.column_stack([cols + 0.5, rows + 0.5]) * grid.resolution_m + grid.origin_xy_m
    ij = np.floor((xy[:, ::-1] - true.origin_xy_m[::-1]) / true.resolution_m).astype(int)
    away = (true.data != value).astype(np.uint8)
    return np.asarray(cv2.distanceTransform(away, cv2.DIST_L2, 5)[ij[:, 0], ij[:, 1]] * true.resolution_m)


def test_the_cloud_lies_on_the_building_without_the_person(truth: Truth, imported: Path) -> None:
    seq = open_dataset(imported).sequence(SEQ)
    dist_m = mesh_distance_m(truth.building, seq.cloud.points_map)
    assert dist_m.size > 2000
    # voxel means of a 3 cm grid sit on planar surfaces (measured p99 1.3 mm), off them only at edges and
    # corners (max 12 mm); a person point left in would sit a body radius off any surface
    assert np.quantile(dist_m, 0.99) < 0.005 and dist_m.max() < 0.03
    report = seq.manifest["report"]["import"]["gta_im"]
    assert report["floor_z_m"] == pytest.approx(0.0, abs=0.02)
    assert report["depth_frames"] == len(range(0, truth.joints.shape[0], 2)) - 1  # NO_IMAGES is even


def test_the_map_agrees_with_the_truth_grid(truth: Truth, imported: Path) -> None:
    """Every cell the import calls occupied lies within one of its cells of a truth wall, every free cell
    within one of its cells of truth floor (the truth grid has 5 cm cells, the import 10 cm ones)."""
    grid, true = open_dataset(imported).sequence(SEQ).grid, truth.building.grid
    occ_m, free_m = distance_to_truth_m(grid, true, OCCUPIED), distance_to_truth_m(grid, true, FREE)
    assert occ_m.size > 300 and free_m.size > 1000
    one_cell_m = grid.resolution_m + true.resolution_m / 2
    assert occ_m.max() <= one_cell_m and np.quantile(occ_m, 0.9) <= grid.resolution_m / 2 + 0.03
    assert free_m.max() <= one_cell_m and np.mean(free_m == 0) > 0.97


def test_realtimeinfo_with_numpy_values_and_no_far_clip(tmp_path: Path, truth: Truth) -> None:
    """Without info_frames.pickle the clip planes come from realtimeinfo.gz ({'frames': [...]}, here gzipped,
    numpy values as the recorder's Python kept them, more frames than the npz but constant planes); a missing
    far clip is GTA-IM's 800 m, said in the report."""
    frames = pickle.loads((truth.folder / "info_frames.pickle").read_bytes())
    folder = _linked_copy(truth, tmp_path)
    (folder / "info_frames.pickle").unlink()
    for f in frames:
        del f["cam_far_clip"]
        f["cam_pos"], f["cam_near_clip"] = np.array(f["cam_pos"]), np.float64(f["cam_near_clip"])
    recorded = frames + frames[:5]  # realtimeinfo.gz also lists the frames gen_npz.py dropped for lack of images
    (folder / "realtimeinfo.gz").write_bytes(gzip.compress(pickle.dumps({"frames": recorded}, protocol=2)))
    out = tmp_path / "out"
    import_gta_im([folder], out, GtaImportParams(rate_hz=RATE_HZ, frame_step=4))
    report = open_dataset(out).sequence("seq").manifest["report"]
    assert report["warnings"] == [f"{len(frames)} frame(s) without cam_far_clip in realtimeinfo.gz: 800 m assumed"]
    assert report["import"]["gta_im"]["clip_planes"] == "realtimeinfo.gz"
    assert report["import"]["gta_im"]["floor_z_m"] == pytest.approx(0.0, abs=0.02)


def _linked_copy(truth: Truth, tmp_path: Path) -> Path:
    """A folder of links to the truth sequence's files (replace one to break it)."""
    folder = tmp_path / "seq"
    folder.mkdir()
    for p in truth.folder.iterdir():
        (folder / p.name).symlink_to(p)
    return folder


class Evil:
    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (print, ("this must never run",))


def _broken_copy(truth: Truth, tmp_path: Path, how: str) -> Path:
    folder = _linked_copy(truth, tmp_path)
    if how == "truncated":
        raw = (truth.folder / "info_frames.npz").read_bytes()
        (folder / "info_frames.npz").unlink()
        (folder / "info_frames.npz").write_bytes(raw[: len(raw) // 2])
        return folder
    if how == "image":
        (folder / "00000.png").unlink()
        (folder / "00000.png").write_bytes(b"not a png")
        return folder
    if how == "pickle":
        (folder / "info_frames.pickle").unlink()
        (folder / "info_frames.pickle").write_bytes(pickle.dumps([Evil()]))
        return folder
    with np.load(truth.folder / "info_frames.npz") as z:
        arrays = {k: z[k] for k in z.files}
    if how == "key":
        del arrays["intrinsics"]
    elif how == "shape":
        arrays["joints_3d_world"] = arrays["joints_3d_world"][:, :18]
    elif how == "transposed":
        arrays["world2cam_trans"] = arrays["world2cam_trans"].transpose(0, 2, 1)
    (folder / "info_frames.npz").unlink()
    np.savez(folder / "info_frames.npz", **arrays)
    return folder


@pytest.mark.parametrize(
    ("how", "says"),
    [
        ("key", "key(s) intrinsics missing"),
        ("shape", "'joints_3d_world' has shape (80, 18, 3), expected (80, 21, 3)"),
        ("transposed", "transpose world2cam_trans"),
        ("pickle", "builtins.print"),
        ("truncated", "not a readable npz"),
        ("image", "00000.png: not a readable image"),
    ],
)
def test_malformed_input_is_refused_with_one_line(truth: Truth, tmp_path: Path, how: str, says: str) -> None:
    folder = _broken_copy(truth, tmp_path, how)
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, ["import", "gta-im", str(truth.folder), str(folder), "-o", str(out)])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip() and "%|" not in line]  # bar aside
    assert len(lines) == 1 and says in lines[0] and "this must never run" not in result.output
    assert not out.exists() and not any(p.name.startswith("out") for p in tmp_path.iterdir() if p != folder)


def test_the_cli_imports_and_says_what_it_made(truth: Truth, tmp_path: Path) -> None:
    out = tmp_path / "gta"
    result = CliRunner().invoke(
        cli, ["import", "gta-im", str(truth.folder), "-o", str(out), "--rate", "5", "--frame-step", "8"]
    )
    assert result.exit_code == 0, result.output
    assert "1 sequence(s)" in result.output and open_dataset(out).sequence_ids == [SEQ]
    assert CliRunner().invoke(cli, ["validate", str(out)]).exit_code == 0


def print_figures(folder: Path) -> None:
    """The figures docs/interop.md quotes: `python tests/interop/test_gta_im.py` (a scratch folder)."""
    import time

    truth = Truth(folder / SEQ)
    t0 = time.perf_counter()
    import_gta_im([truth.folder], folder / "gta", PARAMS)
    seq = open_dataset(folder / "gta").sequence(SEQ)
    print(f"import {time.perf_counter() - t0:.2f} s, {truth.joints.shape[0]} frames of {W} x {H}")
    present = list(seq.meta.joints_present)
    print(f"joints max |err| {np.abs(seq.human.joints_map[:, present] - truth.joints[:, present]).max():.2g} m")
    err_m = []
    for i, z in truth.depth.items():
        depth = decode_depth(np.asarray(cv2.imread(str(truth.folder / f"{i:05d}.png")), np.uint8), NEAR_M, FAR_M)
        near = np.isfinite(z) & (z < 10)
        err_m.append(np.abs(depth[near] - z[near]))
    q = np.quantile(np.concatenate(err_m), [0.5, 0.99, 1.0]) * 1000
    print(f"depth decoded within 10 m: median {q[0]:.2f} mm, p99 {q[1]:.2f} mm, max {q[2]:.2f} mm")
    dist_m = mesh_distance_m(truth.building, seq.cloud.points_map)
    q = np.quantile(dist_m, [0.5, 0.99, 1.0]) * 1000
    print(f"cloud {dist_m.size} points to the mesh: median {q[0]:.1f} mm, p99 {q[1]:.1f} mm, max {q[2]:.1f} mm")
    print(f"floor z {seq.manifest['report']['import']['gta_im']['floor_z_m']} m")
    for name, value in (("occupied", OCCUPIED), ("free", FREE)):
        d_m = distance_to_truth_m(seq.grid, truth.building.grid, value)
        print(f"{d_m.size} {name} cells: {np.mean(d_m == 0):.3f} on a truth {name} cell, max {d_m.max():.3f} m off")


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        print_figures(Path(scratch))

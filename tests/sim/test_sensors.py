"""Rendering of the rig's cameras: capsule bodies against open3d, depth against the building mesh."""

import math

import numpy as np
import pytest
import trimesh

from realim.format.camera import PinholeCamera
from realim.geometry import se3, transform_points
from realim.raw.rig import Mount
from realim.sim.actor import mean_body
from realim.sim.building import default_building
from realim.sim.sensors import Capsules, DepthNoise, SceneRenderer, camera_rays, ray_capsule_depth

CAM = PinholeCamera(160, 120, 120.0, 120.0, 79.5, 59.5, (0.05, -0.08, 0.001, -0.001, 0.02))


def test_unproject_inverts_project_with_distortion() -> None:
    v, u = np.mgrid[0:120:7, 0:160:9].astype(float)
    uv = np.stack([u, v], axis=-1).reshape(-1, 2)
    rays = CAM.unproject(uv)
    back, seen = CAM.project(rays * 2.5)
    assert seen.all() and np.abs(back - uv).max() < 1e-6


def test_capsules_match_open3d_on_a_tessellated_capsule() -> None:
    import open3d as o3d

    a, b, r = np.array([-0.3, 0.1, 2.0]), np.array([0.3, -0.05, 2.4]), 0.12
    axis = b - a
    mesh = trimesh.creation.capsule(height=float(np.linalg.norm(axis)), radius=r, count=[64, 64])
    z = axis / np.linalg.norm(axis)
    x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    mesh.apply_transform(se3(R, 0.5 * (a + b)))  # trimesh's capsule is centred on the origin along z
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor.from_numpy(mesh.vertices.astype(np.float32)),
        o3d.core.Tensor.from_numpy(mesh.faces.astype(np.uint32)),
    )
    rays = camera_rays(CAM).full.reshape(-1, 3)
    origins_dirs = np.hstack([np.zeros_like(rays), rays]).astype(np.float32)
    t_o3d = scene.cast_rays(o3d.core.Tensor.from_numpy(origins_dirs))["t_hit"].numpy()
    t, which = ray_capsule_depth(rays, Capsules(a[None], b[None], np.array([r]), np.array([1])))
    both = np.isfinite(t) & np.isfinite(t_o3d)
    gap = np.abs(t[both] - t_o3d[both])
    assert both.sum() > 400 and np.quantile(gap, 0.95) < 5e-4 and gap.max() < 1e-2  # the mesh's facets
    assert (np.isfinite(t) != np.isfinite(t_o3d)).mean() < 0.01  # they disagree only on silhouette pixels
    assert set(which[np.isfinite(t)].tolist()) == {0}


def test_rendered_depth_lies_on_the_building() -> None:
    """Back-projected with the camera model's pixel centres, the exact depth lands on the mesh (no half-pixel
    offset), and the sensor's depth stays within its noise model."""
    import open3d as o3d

    building = default_building("ha")
    renderer = SceneRenderer(building, noise=DepthNoise(sd_per_m2=0.002, edge_hole_prob=0.0))
    place = building.places[0].xy_m
    mount = Mount((0.0, 0.0, 1.2), math.degrees(0.3), -10.0, 0.0)
    T_map_optical = se3(np.eye(3), np.array([place[0], place[1], 0.0])) @ mount.T_base_optical
    frame = renderer.render(
        camera_rays(CAM), T_map_optical, None, np.random.default_rng(0), depth_max_m=8.0, coarse=False
    )
    ok = np.isfinite(frame.depth_true_m)
    rays = camera_rays(CAM).full
    pts = transform_points(T_map_optical, (rays * frame.depth_true_m[..., None])[ok])
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor.from_numpy(np.asarray(building.mesh.vertices, np.float32)),
        o3d.core.Tensor.from_numpy(np.asarray(building.mesh.faces, np.uint32)),
    )
    dist = scene.compute_distance(o3d.core.Tensor.from_numpy(pts.astype(np.float32))).numpy()
    assert ok.mean() > 0.5 and np.quantile(dist, 0.999) < 1e-3
    sensed = frame.depth_mm.astype(float) * 1e-3
    valid = sensed > 0
    z = frame.depth_true_m[valid]
    assert np.abs(sensed[valid] - z).max() < 6 * 0.002 * z.max() ** 2 + 1e-3
    assert frame.rgb.shape == (120, 160, 3) and frame.rgb[ok].mean() > 20


def test_the_person_is_drawn_where_nearer_and_coarse_render_blocks() -> None:
    building = default_building("ha")
    renderer = SceneRenderer(building)
    place = building.places[0].xy_m
    mount = Mount((0.0, 0.0, 1.0), 0.0, 0.0, 0.0)
    T_map_optical = se3(np.eye(3), np.array([place[0], place[1], 0.0])) @ mount.T_base_optical
    from realim.sim.sensors import body_capsules

    joints = np.zeros((18, 3))
    joints[:, :2] = [place[0] + 2.0, place[1]]
    joints[:, 2] = np.linspace(0.1, 1.6, 18)  # a standing column of joints 2 m ahead
    caps = body_capsules(joints, mean_body())
    rays = camera_rays(CAM, block=2)
    with_body = renderer.render(rays, T_map_optical, caps, np.random.default_rng(1), depth_max_m=6.0)
    without = renderer.render(rays, T_map_optical, None, np.random.default_rng(1), depth_max_m=6.0)
    nearer = with_body.depth_true_m < without.depth_true_m
    assert nearer.any() and np.all(with_body.depth_true_m <= without.depth_true_m)
    assert 1.7 < with_body.depth_true_m[nearer].min() < 2.0  # the body's front surface
    with pytest.raises(Exception, match="render block 3 must divide"):
        camera_rays(CAM, block=3)

"""The hand-made cases of the figure tests: a straight walk whose window geometry is known exactly and sideways
forecasts of it (the fixtures in conftest.py write them as a dataset and prediction files)."""

from pathlib import Path

import numpy as np

from realim.benchmark.prediction import Prediction, make_metadata
from realim.benchmark.protocol import load_protocol
from realim.benchmark.score import load_truth
from realim.format.camera import MountedCamera, PinholeCamera
from realim.format.dataset import open_dataset
from realim.format.maps import OccupancyGrid
from realim.format.sequence import HumanTrack, PointCloud, RobotTrack, Sequence, SequenceMeta
from realim.format.skeleton import ROOT, Joint
from realim.geometry import planar_pose

V1 = load_protocol("realim-v1")
T0_S = 1_700_000_000.0  # a multiple of 1/5 s, so grid frames fall on source frames
SPEED_MPS = 1.0
ROOT_Z_M = 0.9
WALL_Y_M = -3.5  # a wall along x, 3.5 m to the person's right
ROBOT_OFFSET_M = (2.0, -2.0)  # the robot drives ahead and to the right of the person, facing +x
# Each hand-made forecast leaves the present root sideways at 1 m/s: "left" along +y, "right" along -y (metres).
SIDEWAYS = {"left": 1.0, "right": -1.0}


def straight_walk(n: int, rate_hz: float) -> HumanTrack:
    """A person walking along map +x at 1 m/s on y = 0, facing +x (left hip at +y), from x = 0."""
    t = T0_S + np.arange(n) / rate_hz
    joints = np.zeros((n, 18, 3), dtype=np.float32)
    offsets = np.zeros((18, 3))
    offsets[:, 2] = np.linspace(0.6, -0.85, 18)  # head high, feet low
    offsets[[Joint.LEFT_HIP, Joint.LEFT_SHOULDER, Joint.LEFT_KNEE, Joint.LEFT_ANKLE], 1] = 0.12
    offsets[[Joint.RIGHT_HIP, Joint.RIGHT_SHOULDER, Joint.RIGHT_KNEE, Joint.RIGHT_ANKLE], 1] = -0.12
    offsets[[Joint.LEFT_HIP, Joint.RIGHT_HIP], 2] = 0.0
    offsets[ROOT] = 0.0
    joints[:] = offsets
    joints[:, :, 0] += (SPEED_MPS * (t - T0_S))[:, None]
    joints[:, :, 2] += ROOT_Z_M
    conf = np.ones((n, 18), dtype=np.float32)
    return HumanTrack(t=t, joints_map=joints, conf=conf, interpolated=np.zeros(n, dtype=bool))


def straight_sequence() -> Sequence:
    """20 s of the straight walk at 30 Hz, a free 40 x 12 m floor with one wall, the robot ahead with its camera."""
    human = straight_walk(600, 30.0)
    x = SPEED_MPS * (human.t - T0_S)
    T_map_base = planar_pose(x + ROBOT_OFFSET_M[0], np.full_like(x, ROBOT_OFFSET_M[1]), np.zeros_like(x))
    robot = RobotTrack(t=human.t.copy(), T_map_base=T_map_base, source=np.zeros(x.size, dtype=np.uint8))
    data = np.zeros((120, 400), dtype=np.int8)  # 0.1 m cells over x -5..35, y -6..6
    wall_row = int((WALL_Y_M + 6.0) / 0.1)
    data[wall_row, :] = 100
    grid = OccupancyGrid(data=data, resolution_m=0.1, origin_xy_m=(-5.0, -6.0))
    wx, wz = np.meshgrid(np.arange(-5.0, 35.0, 0.05), np.arange(0.3, 1.4, 0.1))
    wall = np.stack([wx.ravel(), np.full(wx.size, WALL_Y_M + 0.05), wz.ravel()], axis=-1).astype(np.float32)
    cloud = PointCloud(points_map=wall, colors=np.full(wall.shape, 128, dtype=np.uint8))
    T_base_optical = np.eye(4)  # looking back along base -x: image right = base +y, image down = base -z
    T_base_optical[:3, :3] = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T_base_optical[:3, 3] = (-0.2, 0.0, 1.0)
    rear = MountedCamera(camera=PinholeCamera.from_fov(640, 480, np.radians(90.0)), T_base_optical=T_base_optical)
    meta = SequenceMeta(id="line_f1_seq1", building="line", actor="a1", rig="sim-im", cameras={"rear": rear})
    return Sequence(meta=meta, human=human, robot=robot, grid=grid, cloud=cloud)


def sideways_prediction(dataset: Path, sideways_mps: float, method: str) -> Prediction:
    """Every test window's forecast: the last observed pose carried sideways (map y) from the present root."""
    ds = open_dataset(dataset)
    truth = load_truth(ds, "default", "test", V1)
    last = truth.history[:, -1:].astype(np.float64)  # (W, 1, 18, 3)
    ahead_s = (np.arange(V1.future) + 1.0) / V1.rate_hz
    joints = np.repeat(last, V1.future, axis=1)
    joints[..., 1] += (sideways_mps * ahead_s)[None, :, None]
    meta = make_metadata(protocol=V1, split="default", set_name="test", method=method,
                         dataset={"name": ds.name, "version": str(ds.manifest["version"])})  # fmt: skip
    return Prediction(window_ids=truth.index.window_ids(), joints=joints.astype(np.float32), samples=None, prob=None,
                      metadata=meta)  # fmt: skip

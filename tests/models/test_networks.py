from dataclasses import replace

import pytest
import torch

from realim.benchmark.protocol import load_protocol
from realim.errors import ModelError
from realim.format.skeleton import ROOT
from realim.models.config import ModelKind, load_config
from realim.models.frames import place_on_path, root_relative
from realim.models.heatmaps import MapGeometry, soft_argmax
from realim.models.network import Forecaster, InputSpec, count_parameters

V1 = InputSpec.of(load_protocol("realim-v1"))


def test_paper_size_has_the_authors_exact_parameter_count() -> None:
    with torch.device("meta"):  # 339 M parameters: counted and shape-checked without allocating 1.4 GB
        model = Forecaster(ModelKind.PATHNET_GRU, load_config("paper"), V1)
        out = model(torch.zeros(2, 15, 18, 3), torch.zeros(2, 40, 40))
    assert model.pathnet is not None
    assert count_parameters(model.pathnet) == 71_274_703
    assert count_parameters(model.posenet) == 268_076_086
    assert count_parameters(model) == 339_350_789
    assert out.path_maps is not None and out.path_maps.shape == (2, 15, 40, 40)
    names = {k for k, _ in model.named_parameters()}  # the authors' module names, so their state dicts map 1:1
    assert {"pathnet.encoder1.enc1conv1.weight", "pathnet.fc1.weight", "posenet.in_gru.weight_hh_l0",
            "posenet.out_gru.weight_ih", "posenet.out_mlp.bias"} <= names  # fmt: skip


@pytest.mark.parametrize("kind", list(ModelKind))
def test_paper_forward_shapes_for_every_model(kind: ModelKind) -> None:
    with torch.device("meta"), torch.no_grad():
        model = Forecaster(kind, load_config("paper"), V1)
        out = model(torch.zeros(2, 15, 18, 3), torch.zeros(2, 40, 40))
    assert out.path_xy.shape == (2, 15, 2) and out.joints.shape == (2, 15, 18, 3)
    assert (out.path_maps is None) == (kind is ModelKind.TR)
    pathnet = 71_274_703 if kind.uses_pathnet else 0
    pose = {ModelKind.PATHNET_GRU: 268_076_086, ModelKind.PATHNET_TR: 12_692_022, ModelKind.TR: 12_691_512}[kind]
    assert count_parameters(model) == pathnet + pose


@torch.no_grad()
@pytest.mark.parametrize("kind", list(ModelKind))
def test_compact_forward_shapes_for_every_model(kind: ModelKind) -> None:
    torch.manual_seed(0)
    model = Forecaster(kind, load_config("compact"), V1).eval()
    history = torch.randn(3, 15, 18, 3) * 0.3
    with torch.no_grad():
        out = model(history, torch.rand(3, 40, 40))
    assert out.path_xy.shape == (3, 15, 2) and out.joints.shape == (3, 15, 18, 3)
    assert (out.path_maps is None) == (kind is ModelKind.TR)
    if out.path_maps is not None:  # frame k's path is the soft-argmax of heatmap channel k (the intended layout)
        assert float(out.path_maps.min()) > 0.0 and float(out.path_maps.max()) < 1.0
        assert torch.allclose(out.path_xy, soft_argmax(out.path_maps, V1.geometry), atol=1e-5)
    assert count_parameters(model) < 1_000_000  # compact: shipped weights stay a few MB


def test_any_protocol_shape_builds_and_a_bad_map_size_is_refused() -> None:
    spec = InputSpec(history=8, future=12, joints=18, geometry=MapGeometry(48, 4.8))
    model = Forecaster(ModelKind.PATHNET_GRU, load_config("compact"), spec).eval()
    with torch.no_grad():
        out = model(torch.zeros(2, 8, 18, 3), torch.zeros(2, 48, 48))
    assert out.joints.shape == (2, 12, 18, 3) and out.path_maps is not None and out.path_maps.shape == (2, 12, 48, 48)
    with pytest.raises(ModelError, match=r"local map size \(30\) must be divisible by 8"):
        Forecaster(ModelKind.PATHNET_GRU, load_config("compact"), replace(spec, geometry=MapGeometry(30, 3.0)))


@torch.no_grad()
def test_pose_networks_place_relative_poses_on_the_path_they_follow() -> None:
    torch.manual_seed(1)
    history = torch.randn(2, 15, 18, 3)
    path = torch.randn(2, 15, 2)
    for kind in (ModelKind.PATHNET_GRU, ModelKind.PATHNET_TR):
        model = Forecaster(kind, load_config("compact"), V1).eval()
        relative, followed = model.posenet(history, path)
        assert followed is path
        joints = model.follow(history, path)
        offset = joints[:, :, ROOT, :2] - path  # the root moves off the path only by the net's own root offset
        assert torch.allclose(offset, relative[:, :, ROOT, :2], atol=1e-6)
        assert torch.allclose(joints[:, :, ROOT, 2] - relative[:, :, ROOT, 2], history[:, -1:, ROOT, 2].expand(2, 15))
        with pytest.raises(ValueError, match="follows a path"):
            model.posenet(history, None)


def test_root_relative_and_place_on_path_are_inverse_on_the_root() -> None:
    joints = torch.randn(1, 4, 18, 3)
    joints[0, 1, 5] = float("nan")
    rel = root_relative(joints)
    assert torch.all(rel[:, :, ROOT] == 0) and rel[0, 1, 5].eq(0).all()  # missing joints read as 0
    placed = place_on_path(rel, joints[:, :, ROOT, :2], joints[:, -1, ROOT, 2])
    assert torch.allclose(placed[:, :, ROOT, :2], joints[:, :, ROOT, :2])
    assert torch.allclose(placed[:, :, ROOT, 2], joints[:, -1:, ROOT, 2].expand(1, 4))

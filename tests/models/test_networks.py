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
from realim.models.pathnet import fold_batch_norm
from realim.models.posenet import PoseNet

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
        assert float(relative[:, :, ROOT, :2].abs().max()) > 1e-3  # the net does predict a root offset ...
        assert torch.allclose(joints[:, :, ROOT, :2], path, atol=1e-6)  # ... and the root stays on the path
        assert torch.allclose(
            joints - joints[:, :, ROOT : ROOT + 1], relative - relative[:, :, ROOT : ROOT + 1], atol=1e-6
        )
        assert torch.allclose(joints[:, :, ROOT, 2] - relative[:, :, ROOT, 2], history[:, -1:, ROOT, 2].expand(2, 15))
        with pytest.raises(ValueError, match="follows a path"):
            model.posenet(history, None)
    # TR alone, whose root only L_pose supervises, keeps the authors' placing: a root offset in its pose moves
    # its path (head output 0, the pose's root 0.5 m ahead: the root goes 0.5 m ahead)
    tr = Forecaster(ModelKind.TR, load_config("compact"), V1).eval()
    head = tr.posenet.head
    assert isinstance(head, torch.nn.Linear)
    torch.nn.init.zeros_(head.weight)
    torch.nn.init.zeros_(head.bias)
    head.bias[3 * ROOT] = 0.5
    out = tr(history, torch.zeros(2, 40, 40))
    assert torch.allclose(out.path_xy, torch.tensor([0.5, 0.0]).expand(2, 15, 2))
    assert torch.allclose(out.joints[:, :, ROOT, :2], out.path_xy, atol=1e-6)


def test_root_relative_and_place_on_path_are_inverse_on_the_root() -> None:
    joints = torch.randn(1, 4, 18, 3)
    joints[0, 1, 5] = float("nan")
    rel = root_relative(joints)
    assert torch.all(rel[:, :, ROOT] == 0) and rel[0, 1, 5].eq(0).all()  # missing joints read as 0
    placed = place_on_path(rel, joints[:, :, ROOT, :2], joints[:, -1, ROOT, 2])
    assert torch.allclose(placed[:, :, ROOT, :2], joints[:, :, ROOT, :2])
    assert torch.allclose(placed[:, :, ROOT, 2], joints[:, -1:, ROOT, 2].expand(1, 4))


@torch.no_grad()
def test_posenet_decoder_is_the_authors_step_by_step_loop() -> None:
    """The decoder's composed products compute the authors' loop: out_enc(cat[pose, path point]), GRU cell,
    out_mlp, one step after another (written out here independently)."""
    torch.manual_seed(2)
    net = Forecaster(ModelKind.PATHNET_GRU, load_config("compact"), V1).eval().posenet
    assert isinstance(net, PoseNet)
    history, path = torch.randn(3, 15, 18, 3) * 0.3, torch.randn(3, 15, 2)
    relative = root_relative(history)
    feat = torch.cat([net.pose_enc(relative.reshape(3, 15, -1)), net.traj_enc(history[:, :, ROOT, :2])], dim=-1)
    state, pose, expected = net.in_gru(feat)[1][0], relative[:, -1].reshape(3, -1), []
    for k in range(15):
        state = net.out_gru(net.out_enc(torch.cat([pose, path[:, k]], dim=-1)), state)
        pose = net.out_mlp(state)
        expected.append(pose)
    got, _ = net(history, path)
    assert torch.allclose(got, torch.stack(expected, dim=1).reshape(3, 15, 18, 3), atol=1e-5)


@torch.no_grad()
def test_the_inference_copy_forecasts_the_same_and_leaves_the_model_trainable() -> None:
    torch.manual_seed(3)
    model = Forecaster(ModelKind.PATHNET_GRU, load_config("compact"), V1)
    history, local_map = torch.randn(4, 15, 18, 3) * 0.3, torch.rand(4, 40, 40) * 3
    model.train()
    model(history, local_map)  # batch-norm running statistics away from their initial values
    model.eval()
    fast = model.for_inference()
    a, b = model(history, local_map), fast(history, local_map)
    assert torch.allclose(a.path_maps, b.path_maps, atol=1e-5) and torch.allclose(a.joints, b.joints, atol=1e-5)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fast.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # the original is untouched
    assert model.pathnet is not None
    with pytest.raises(ModelError, match="fold only eval-mode"):
        fold_batch_norm(model.pathnet.encoder1.train())


@torch.no_grad()
def test_the_refinement_head_starts_at_the_soft_argmax_and_reaches_past_the_map() -> None:
    config = load_config("compact")
    assert config.pathnet.refine  # `compact` has it; the count below compares with the same model without it
    model = Forecaster(ModelKind.PATHNET_GRU, config, V1).eval()
    history, local_map = torch.randn(2, 15, 18, 3) * 0.3, torch.zeros(2, 40, 40)
    out = model(history, local_map)
    assert out.path_maps is not None
    assert torch.allclose(out.path_xy, soft_argmax(out.path_maps, V1.geometry), atol=1e-6)  # zero offsets at start
    assert model.pathnet is not None and model.pathnet.fc_refine is not None
    model.pathnet.fc_refine.bias.fill_(5.0)  # 5 m: the soft-argmax alone never leaves the map's +-3.9 m
    assert float(model(history, local_map).path_xy.min()) > 1.0
    plain = replace(config, pathnet=replace(config.pathnet, refine=False))
    count = count_parameters(Forecaster(ModelKind.PATHNET_GRU, plain, V1))
    assert count_parameters(model) == count + 128 * 30 + 30  # one linear layer: width 128 -> 15 frames x (x, y)

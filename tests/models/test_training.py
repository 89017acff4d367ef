import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from realim.benchmark.inputs import WindowDataset
from realim.benchmark.protocol import load_protocol
from realim.errors import ModelError, OutputExistsError
from realim.format.dataset import open_dataset
from realim.format.skeleton import ROOT, Joint
from realim.models.checkpoint import Checkpoint, build_model, data_record, load_checkpoint
from realim.models.config import ModelConfig, ModelKind, PoseNetConfig, TransformerConfig, load_config
from realim.models.heatmaps import label_heatmaps
from realim.models.losses import heatmap_loss, weighted_sum
from realim.models.network import Forecaster, InputSpec
from realim.models.predictor import forecast
from realim.models.training import (
    MIRROR_JOINTS,
    TrainRequest,
    WindowTensors,
    _early_stop,
    _Optimisation,
    augment,
    loss_terms,
    train_model,
)

V1 = load_protocol("realim-v1")


def short(epochs: int = 2) -> ModelConfig:
    """`compact` at tiny widths and a short schedule: the training machinery at test speed."""
    compact = load_config("compact")
    return replace(
        compact,
        pathnet=replace(compact.pathnet, features=4, mlp_width=32),
        posenet=PoseNetConfig(mlp_width=16, gru_width=32),
        transformer=TransformerConfig(width=16, heads=2, layers=1, ff_width=32),
        train=replace(compact.train, epochs=epochs, batch_size=128),
    )


def request(
    sim_dataset: Path,
    out: Path,
    kind: ModelKind = ModelKind.PATHNET_GRU,
    *,
    config: ModelConfig | None = None,
    resume: bool = False,
    pathnet_from: Path | None = None,
) -> TrainRequest:
    """A CPU run on the default split of `sim_dataset`, with `short()` unless another config is given."""
    return TrainRequest(kind=kind, config=short() if config is None else config, protocol=V1, dataset=sim_dataset,
                        split="default", out=out, resume=resume, pathnet_from=pathnet_from, device="cpu")  # fmt: skip


def test_a_tiny_training_run_overfits_a_handful_of_windows(sim_dataset: Path) -> None:
    ds = WindowDataset(open_dataset(sim_dataset), "default", "train", V1)
    data = WindowTensors.of(ds).take(torch.linspace(0, len(ds) - 1, 6).long(), torch.device("cpu"))
    torch.manual_seed(0)
    config = load_config("compact")
    model = Forecaster(ModelKind.PATHNET_GRU, config, InputSpec.of(V1)).train()
    steps = 100
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, steps)
    losses, traj = [], []
    for _ in range(steps):
        terms = loss_terms(model, data, config.loss, train_pathnet=True)
        loss = weighted_sum(terms, config.loss)
        optimizer.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]  # torch leaves Tensor.backward unannotated
        optimizer.step()
        schedule.step()
        losses.append(loss.item())
        traj.append(terms["traj"].item())
    # every term is in the sum; the heatmap BCE against Gaussian labels cannot fall below their own entropy
    labels = label_heatmaps(data.future[:, :, ROOT, :2], model.spec.geometry, config.pathnet.label_std_cells)
    floor = config.loss.map * heatmap_loss(labels, labels, config.loss.bce_scale).item()
    assert losses[-1] - floor < (losses[0] - floor) / 10
    assert traj[-1] < traj[0] / 10  # the soft-argmax path itself is learnt, not only the heatmap background


@pytest.mark.parametrize("kind", [ModelKind.PATHNET_GRU, ModelKind.TR])
def test_interrupted_training_resumes_to_identical_weights_and_predictions(
    sim_dataset: Path, tmp_path: Path, kind: ModelKind
) -> None:
    straight = train_model(request(sim_dataset, tmp_path / "a.pt", kind), progress=False)

    def stop_after_first(ckpt: Checkpoint) -> None:
        if ckpt.epoch == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_model(request(sim_dataset, tmp_path / "b.pt", kind), progress=False, on_epoch=stop_after_first)
    half = load_checkpoint(tmp_path / "b.pt")
    assert half.epoch == 1 and half.training is not None and not half.complete
    resumed = train_model(request(sim_dataset, tmp_path / "b.pt", kind, resume=True), progress=False)
    assert resumed.epoch == 2 and resumed.training is None  # a finished run keeps no optimizer state
    assert straight.weights.keys() == resumed.weights.keys()
    assert all(torch.equal(straight.weights[k], resumed.weights[k]) for k in straight.weights)
    assert [r["train_loss"] for r in straight.log] == [r["train_loss"] for r in resumed.log]

    test = WindowDataset(open_dataset(sim_dataset), "default", "test", V1)
    batch = test.batch(np.arange(len(test)), with_future=False)
    a = forecast(build_model(load_checkpoint(tmp_path / "a.pt")), batch)
    b = forecast(build_model(load_checkpoint(tmp_path / "b.pt")), batch)
    assert a.shape == (len(test), 15, 18, 3) and np.array_equal(a, b)
    assert straight.log[-1]["val_path_mm"] > 0 and straight.data["split"] == "default"
    assert len(straight.data["sha256"]) == 64 and straight.protocol["sha256"] == V1.sha256


def test_training_refuses_what_it_must_not_do(sim_dataset: Path, tmp_path: Path) -> None:
    taken = tmp_path / "taken.pt"
    taken.write_bytes(b"someone else's")
    with pytest.raises(OutputExistsError, match="exists already"):
        train_model(request(sim_dataset, taken), progress=False)
    assert taken.read_bytes() == b"someone else's"
    done = train_model(request(sim_dataset, tmp_path / "done.pt", config=short(1)), progress=False)
    assert done.complete
    with pytest.raises(ModelError, match=r"the run is complete \(1 epochs\)"):
        train_model(request(sim_dataset, tmp_path / "done.pt", config=short(3), resume=True), progress=False)
    with pytest.raises(ModelError, match="resume it with the same --model and --config"):
        train_model(request(sim_dataset, tmp_path / "done.pt", ModelKind.TR, resume=True), progress=False)
    with pytest.raises(ModelError, match="both the new model and the checkpoint must have a PathNet"):
        train_model(request(sim_dataset, tmp_path / "x.pt", ModelKind.TR, pathnet_from=tmp_path / "done.pt"),
                    progress=False)  # fmt: skip
    assert not (tmp_path / "x.pt").exists()


def test_pathnet_from_another_checkpoint_is_copied_and_stays_frozen(sim_dataset: Path, tmp_path: Path) -> None:
    source = train_model(request(sim_dataset, tmp_path / "pg.pt", config=short(1)), progress=False)
    ptr = train_model(request(sim_dataset, tmp_path / "ptr.pt", ModelKind.PATHNET_TR, config=short(1),
                              pathnet_from=tmp_path / "pg.pt"), progress=False)  # fmt: skip
    assert ptr.frozen == ("pathnet",) and ptr.data["pathnet_from"].endswith("pg.pt")
    shared = [k for k in source.weights if k.startswith("pathnet.")]
    assert shared and all(torch.equal(source.weights[k], ptr.weights[k]) for k in shared)
    assert set(ptr.log[-1]["train_terms"]) == {"pose"}  # only the pose network trained


def test_broken_checkpoints_fail_in_one_line(tmp_path: Path) -> None:
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ModelError, match="not a realim checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(ModelError, match="field 'format' must be 'realim-checkpoint'"):
        load_checkpoint(tmp_path / "other.pt")
    torch.save({"format": "realim-checkpoint", "data": Path("x")}, tmp_path / "pickled.pt")
    with pytest.raises(ModelError, match="never unpickles"):
        load_checkpoint(tmp_path / "pickled.pt")
    with pytest.raises(ModelError, match="checkpoint file is missing"):
        load_checkpoint(tmp_path / "missing.pt")


def test_a_split_file_is_recorded_by_its_name_and_sets_not_its_path(sim_dataset: Path, tmp_path: Path) -> None:
    ds = open_dataset(sim_dataset)
    doc = json.loads((sim_dataset / "splits" / "default.json").read_text()) | {"name": "mine"}
    (tmp_path / "elsewhere.json").write_text(json.dumps(doc))
    by_file, by_name = data_record(ds, str(tmp_path / "elsewhere.json")), data_record(ds, "default")
    assert by_file["split"] == "mine" and str(tmp_path) not in json.dumps(by_file)
    assert by_file["split_sha256"] == by_name["split_sha256"]  # the same sets
    doc["sets"]["train"] = doc["sets"]["train"][1:]
    (tmp_path / "fewer.json").write_text(json.dumps(doc))
    assert data_record(ds, str(tmp_path / "fewer.json"))["split_sha256"] != by_name["split_sha256"]


def _blob_windows(n: int) -> WindowTensors:
    """n windows: the first history root at actor (1, 0, 0.9), random other joints, one 3 x 3-cell obstacle
    covering x in [1.8, 2.4), y in [0.8, 1.4) (centre (2.1, 1.1)) on an otherwise free map."""
    gen = torch.Generator().manual_seed(4)
    history = torch.randn(n, 15, 18, 3, generator=gen)
    history[:, 0, ROOT] = torch.tensor([1.0, 0.0, 0.9])
    local_map = torch.zeros(n, 40, 40)
    local_map[:, 24:27, 29:32] = 3.0  # rows = (y + 4) / 0.2, columns = (x + 4) / 0.2
    return WindowTensors(history, torch.randn(n, 15, 18, 3, generator=gen), local_map)


def test_mirror_augmentation_flips_map_and_joints_together_and_twice_is_identity() -> None:
    batch = _blob_windows(64)
    train = replace(load_config("compact").train, mirror=True)
    out = augment(batch, train, torch.Generator().manual_seed(0))
    flipped = out.local_map[:, 15, 29] > 0  # the blob's row 24 -> 39 - 24
    assert 10 < int(flipped.sum()) < 54  # about half
    swap = list(MIRROR_JOINTS)
    assert swap[Joint.LEFT_HIP] == Joint.RIGHT_HIP and swap[ROOT] == ROOT
    expected = batch.history[flipped][:, :, swap] * torch.tensor([1.0, -1.0, 1.0])
    assert torch.equal(out.history[flipped], expected)
    assert torch.equal(out.history[~flipped], batch.history[~flipped])
    assert torch.equal(out.local_map[flipped], batch.local_map[flipped].flip(-2))
    again = augment(out, train, torch.Generator().manual_seed(0))  # the same draws flip the same windows back
    assert torch.equal(again.history, batch.history) and torch.equal(again.future, batch.future)
    assert torch.equal(again.local_map, batch.local_map)


def test_rotation_augmentation_turns_the_map_with_the_joints() -> None:
    batch = _blob_windows(32)
    train = replace(load_config("compact").train, rotate_deg=90.0, mirror=False)  # rotations alone
    out = augment(batch, train, torch.Generator().manual_seed(1))
    first = out.history[:, 0, ROOT]
    angle = torch.atan2(first[:, 1], first[:, 0])  # where (1, 0) went
    assert float(angle.abs().max()) <= math.pi / 2 + 1e-6 and float(angle.abs().max()) > 0.5
    assert torch.allclose(first[:, 2], torch.full((32,), 0.9)) and torch.allclose(
        first[:, :2].norm(dim=-1), torch.ones(32)
    )
    centres = (torch.arange(40) + 0.5) * 0.2 - 4.0
    weight = out.local_map / out.local_map.sum((-1, -2), keepdim=True)
    blob = torch.stack([(weight.sum(-2) * centres).sum(-1), (weight.sum(-1) * centres).sum(-1)], dim=-1)
    c, s = torch.cos(angle), torch.sin(angle)
    expected = torch.stack([2.1 * c - 1.1 * s, 2.1 * s + 1.1 * c], dim=-1)  # the blob's centre turned as (1, 0)
    assert float((blob - expected).norm(dim=-1).max()) < 0.1


def test_early_stopping_keeps_each_networks_best_epoch_and_stops_after_patience() -> None:
    config = short()
    model = Forecaster(ModelKind.PATHNET_GRU, config, InputSpec.of(V1))
    opt = _Optimisation(model, config.train, train_pathnet=True)
    log: list[dict[str, Any]] = []
    stops = []
    for epoch, (path_mm, pose_mm) in enumerate([(5.0, 2.0), (3.0, 3.0), (4.0, 1.0), (4.0, 2.0), (4.0, 2.0)], 1):
        log.append({"epoch": epoch, "val_path_mm": path_mm, "val_pose_mm": pose_mm})
        weights = {k: torch.full_like(v, epoch, dtype=torch.float32) for k, v in model.state_dict().items()}
        stops.append(_early_stop(log, 2, opt, weights, two_networks=True))
    assert stops == [False, False, False, False, True]  # the last improvement (pose) was epoch 3
    assert opt.best is not None
    assert all(float(v.flatten()[0]) == (2 if k.startswith("pathnet.") else 3) for k, v in opt.best.items())
    assert log[-1]["best_epoch_val_path_mm"] == 2 and log[-1]["best_epoch_val_pose_mm"] == 3
    assert not _early_stop(log, 0, opt, weights, two_networks=True)  # patience 0: never

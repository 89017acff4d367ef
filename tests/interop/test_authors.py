"""`realim export authors` / `realim import authors`: the authors' preprocessed npz, read the way their released
loader reads it (datasets/dataset_gta.py, ../shared/reference/protocol.md 2.1-2.3), checked against realim's own
windows, actor frames, local maps and heatmaps; and the round trip back into canonical sequences."""

from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner, Result

from realim.benchmark.inputs import WindowDataset
from realim.benchmark.protocol import load_protocol
from realim.benchmark.windows import load_resampled
from realim.cli import cli
from realim.format.dataset import open_dataset
from realim.format.skeleton import ROOT
from realim.interop.authors import binary_maps, gaussian_maps
from realim.models.heatmaps import MapGeometry, binary_heatmaps, gaussian_heatmaps

SIZE, EXTENT_M = 40, 4.0  # realim-v1's local map = the authors' Real-IM cfg (map_size 40, max_dist 4.0 m)


def invoke(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def exported(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("authors") / "train"
    result = invoke("export", "authors", sim_dataset, "--split", "default", "--set", "train", "-o", out)
    assert result.exit_code == 0, result.output
    return out


def authors_items(path: Path) -> list[dict[str, np.ndarray]]:
    """What their loader makes of one file: np.load(allow_pickle=True), read into memory once, items fidx = 0 ...
    T - 30."""
    with np.load(path, allow_pickle=True) as npz:
        data = {key: npz[key] for key in npz.files}
    n_frames = data["joints"].shape[0]
    items = []
    for fidx in range(n_frames - 29):
        pose = data["joints_a"][fidx] * 1.0  # scale = 1.0: metres
        items.append(
            {
                "key": np.array(f"{path.stem}.{fidx}"),
                "pose_hist": pose[:15],
                "pose_fut": pose[15:],
                "mat": data["pose_a_mat_list"][fidx],
                "occ": data["occ_map_list"][fidx],
                "hist_maps": data["traj_map_hist"][fidx],
                "label_maps": data["traj_map_label"][fidx],
            }
        )
    return items


def test_exported_files_load_as_the_authors_loader_reads_them_and_match_realims_windows(
    sim_dataset: Path, exported: Path
) -> None:
    ds = open_dataset(sim_dataset)
    protocol = load_protocol("realim-v1")
    windows = WindowDataset(ds, "default", "train", protocol)
    by_id = {str(w): i for i, w in enumerate(windows.window_ids)}
    train = ds.split("default").sets["train"]
    assert sorted(p.stem for p in exported.glob("*.npz")) == sorted(train)
    n_items = 0
    for seq_id in train:
        path = exported / f"{seq_id}.npz"
        data = np.load(path, allow_pickle=True)
        assert data["joints"].dtype == np.float32 and data["scene_colors"].dtype == np.uint8
        track = load_resampled(ds.sequence(seq_id), protocol)
        np.testing.assert_array_equal(data["joints"], track.joints_map)  # world frame, the 5 Hz grid
        np.testing.assert_allclose(data["scene_points"], ds.sequence(seq_id).cloud.points_map)
        for fidx, item in enumerate(authors_items(path)):
            i = by_id[str(item["key"])]  # the authors' key "{seq}.{fidx}" is realim's window id
            batch = windows.batch(np.array([i]))
            assert item["pose_hist"].shape == (15, 18, 3) and item["occ"].shape == (1, SIZE, SIZE, 1)
            np.testing.assert_allclose(item["mat"], batch.T_map_actor[0], atol=1e-9)
            np.testing.assert_allclose(item["pose_hist"], batch.history_actor[0], atol=1e-5)
            assert batch.future_actor is not None
            np.testing.assert_allclose(item["pose_fut"], batch.future_actor[0], atol=1e-5)
            np.testing.assert_array_equal(item["occ"][0, :, :, 0], batch.local_map[0])
            # actor frame: x along the heading, origin the last history root
            np.testing.assert_allclose(item["pose_hist"][-1, ROOT], 0.0, atol=1e-5)
            np.testing.assert_allclose(item["mat"] @ np.r_[item["pose_fut"][3, 0], 1.0],
                                       np.r_[data["joints"][fidx + 18, 0], 1.0], atol=1e-4)  # fmt: skip
            n_items += 1
        occ = data["occ_map_list"]
        assert set(np.unique(occ)) <= {-1.0} | set(range(0, 200))  # counts, 0 free, -1 unknown
        assert (occ > 0).any() and (occ == 0).any()
    assert n_items == len(windows)


def test_heatmaps_are_the_authors_encodings(exported: Path) -> None:
    data = np.load(sorted(exported.glob("*.npz"))[0], allow_pickle=True)
    root_xy = data["joints_a"][:, :, ROOT, :2]
    geometry = MapGeometry(size=SIZE, extent_m=EXTENT_M)
    # the authors centre Gaussians on (p + d) / cell, realim's models on cell centres: half a cell apart
    half_cell = torch.tensor(EXTENT_M / SIZE, dtype=torch.float64)
    expected_hist = gaussian_heatmaps(torch.from_numpy(root_xy[:, :15].astype(np.float64)) + half_cell, geometry)
    np.testing.assert_allclose(data["traj_map_hist"][..., 0], expected_hist.numpy(), atol=1e-6)
    assert data["traj_map_hist"].shape == (root_xy.shape[0], 15, SIZE, SIZE, 1)
    assert data["traj_map_hist"].max() == pytest.approx(1 / (2 * np.sqrt(2 * np.pi)), abs=1e-6)  # 0.1995
    expected_label = binary_heatmaps(torch.from_numpy(root_xy[:, 15:].astype(np.float64)), geometry)
    np.testing.assert_array_equal(data["traj_map_label"][..., 0], expected_label.numpy())
    assert (data["traj_map_label"].sum(axis=(2, 3, 4)) == 1).all()
    # row = actor y, column = actor x: a point at (x, y) = (1.0, -2.0) lands in column 25, row 10
    one = binary_maps(np.array([1.0, -2.0]), SIZE, EXTENT_M)
    assert np.argwhere(one == 1).tolist() == [[10, 25]]
    peak = np.unravel_index(gaussian_maps(np.array([1.05, -1.95]), SIZE, EXTENT_M).argmax(), (SIZE, SIZE))
    assert [int(i) for i in peak] == [10, 25]


def test_import_gives_back_the_joints_and_the_cloud(sim_dataset: Path, exported: Path, tmp_path: Path) -> None:
    out = tmp_path / "imported"
    files = sorted(exported.glob("*.npz"))
    result = invoke("import", "authors", *files, "--licence", "test licence", "-o", out)
    assert result.exit_code == 0, result.output
    assert invoke("validate", out).exit_code == 0
    protocol = load_protocol("realim-v1")
    source = open_dataset(sim_dataset)
    for path in files:
        reader = open_dataset(out).sequence(path.stem)
        track = load_resampled(source.sequence(path.stem), protocol)
        np.testing.assert_allclose(reader.human.joints_map, track.joints_map, atol=1e-6)
        np.testing.assert_allclose(reader.human.t, track.t)
        np.testing.assert_allclose(reader.cloud.points_map, source.sequence(path.stem).cloud.points_map, atol=1e-6)
        assert reader.manifest["source"]["licence"] == "test licence"
        assert reader.manifest["report"]["import"]["kind"] == "authors"
        # the mosaic of local maps: where the person walked is free, and the source map agrees on occupied cells
        grid, truth = reader.grid, source.sequence(path.stem).grid
        walked = reader.human.root_map[:, :2]
        assert (grid.value_at(walked) == 0).mean() > 0.9
        occupied = grid.cell_centers(np.argwhere(grid.data == 100))
        assert truth.clearance_at(occupied).mean() < 0.3  # occupied cells sit on or next to real obstacles


def test_malformed_npz_is_refused_with_one_line(exported: Path, tmp_path: Path) -> None:
    data = dict(np.load(sorted(exported.glob("*.npz"))[0]))
    broken = tmp_path / "broken.npz"
    data["pose_a_mat_list"] = data["pose_a_mat_list"].copy()
    data["pose_a_mat_list"][5, 0, 3] += 0.5
    np.savez(broken, **data)
    out = tmp_path / "out"
    result = invoke("import", "authors", broken, "-o", out)
    assert result.exit_code == 2 and "window 5: joints_a mapped by pose_a_mat_list is 500.0 mm off" in result.output
    del data["joints_a"]
    np.savez(broken, **data)
    result = invoke("import", "authors", broken, "-o", out)
    assert result.exit_code == 2 and "no 'joints_a' array" in result.output
    assert not out.exists()


def test_export_refuses_a_protocol_with_other_windows(sim_dataset: Path, tmp_path: Path) -> None:
    import json

    doc = json.loads((Path(__file__).parents[2] / "realim/benchmark/protocols/realim-v1.json").read_text())
    doc.update(name="longer", history=10, future=20)
    protocol = tmp_path / "longer.json"
    protocol.write_text(json.dumps(doc))
    result = invoke("export", "authors", sim_dataset, "--protocol", protocol, "-o", tmp_path / "out")
    assert result.exit_code == 2 and "10 + 20 frame windows; the authors' loader reads 15 + 15" in result.output
    assert not (tmp_path / "out").exists()


def test_export_of_a_set_the_split_lacks_is_refused(sim_dataset: Path, tmp_path: Path) -> None:
    result = invoke("export", "authors", sim_dataset, "--set", "holdout", "-o", tmp_path / "out")
    assert result.exit_code == 2 and "split 'default' has no set 'holdout' (has train, val, test)" in result.output
    assert not (tmp_path / "out").exists()

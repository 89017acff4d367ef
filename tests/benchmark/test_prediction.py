"""The prediction-file validator: every way a file can be wrong gets one clear error."""

import io
import json
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from realim.benchmark.prediction import Prediction, make_metadata, read_prediction, write_prediction
from realim.benchmark.protocol import load_protocol
from realim.cli import cli
from realim.errors import SubmissionError
from realim.io import write_npz
from realim.typing import NDArrayF32, NDArrayStr

V1 = load_protocol("realim-v1")
IDS = np.array([f"ha_f1_seq1.{i}" for i in range(6)])


def arrays(**changes: np.ndarray | None) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    meta = make_metadata(protocol=V1, split="default", set_name="test", dataset={"name": "sim-im"}, method="test")
    base: dict[str, np.ndarray | None] = {
        "window_id": IDS[::-1].copy(),  # any order
        "joints": rng.normal(size=(6, 15, 18, 3)).astype(np.float32),
        "metadata": np.array(json.dumps(meta)),
    }
    base.update(changes)
    return {k: v for k, v in base.items() if v is not None}


def load(path: Path, **kwargs: int) -> Prediction:
    return read_prediction(path, protocol=V1, expected_ids=IDS, split="default", set_name="test", **kwargs)


def write(tmp_path: Path, a: dict[str, np.ndarray]) -> Path:
    path = tmp_path / "pred.npz"
    write_npz(path, a)
    return path


def test_valid_file_is_reordered_to_the_expected_ids(tmp_path: Path) -> None:
    a = arrays()
    pred = load(write(tmp_path, a))
    assert pred.window_ids.tolist() == IDS.tolist()
    assert np.array_equal(pred.joints[0], a["joints"][-1]) and not pred.path_only


def test_write_then_read_round_trip_with_samples(tmp_path: Path) -> None:
    meta = make_metadata(protocol=V1, split="default", set_name="test", dataset={"name": "x"}, method="m")
    joints = np.zeros((6, 15, 18, 3), np.float32)
    samples = np.zeros((6, 3, 15, 18, 3), np.float32)
    prob = np.full((6, 3), 1 / 3, np.float32)
    write_prediction(tmp_path / "p.npz", Prediction(IDS, joints, samples, prob, meta))
    back = load(tmp_path / "p.npz")
    assert back.samples is not None and back.samples.shape == (6, 3, 15, 18, 3) and back.metadata == meta


def nan_root(a: NDArrayF32) -> NDArrayF32:
    a = a.copy()
    a[0, 0, 17] = np.nan
    return a


def nan_limb(a: NDArrayF32) -> NDArrayF32:
    a = a.copy()
    a[2, 3, 4, 1] = np.nan
    return a


def inf(a: NDArrayF32) -> NDArrayF32:
    a = a.copy()
    a[1, 1, 1, 1] = np.inf
    return a


def meta_with(**changes: object) -> NDArrayStr:
    meta = make_metadata(protocol=V1, split="default", set_name="test", dataset={"name": "sim-im"}, method="t")
    meta.update(changes)
    return np.array(json.dumps(meta))


J = arrays()["joints"]
CASES: list[tuple[str, Callable[[], dict[str, np.ndarray]], str]] = [
    ("missing ids", lambda: arrays(window_id=IDS[:5], joints=J[:5]), "1 window ids are missing, e.g. 'ha_f1_seq1.5'"),
    ("extra ids", lambda: arrays(window_id=np.append(IDS, "zz.1"), joints=np.concatenate([J, J[:1]])),
     "1 window ids are not in the scored set, e.g. 'zz.1'"),
    ("duplicate ids", lambda: arrays(window_id=np.append(IDS[:5], IDS[0])), "appears 2 times"),
    ("ids not strings", lambda: arrays(window_id=np.arange(6)), "'window_id' must be a (W,) string array"),
    ("wrong shape", lambda: arrays(joints=J[:, :10]), "'joints' must be (6, 15, 18, 3) float32"),
    ("wrong dtype", lambda: arrays(joints=J.astype(np.float64)), "got float64"),
    ("nan root", lambda: arrays(joints=nan_root(J)), "NaN in the root joint (17)"),
    ("some nan limbs", lambda: arrays(joints=nan_limb(J)), "only path-only files"),
    ("infinite", lambda: arrays(joints=inf(J)), "1 infinite values"),
    ("missing joints", lambda: arrays(joints=None), "array 'joints' is missing"),
    ("unknown array", lambda: arrays(extra=np.zeros(2)), "unknown arrays ['extra']"),
    ("no metadata", lambda: arrays(metadata=None), "'metadata' must be a 0-d string array"),
    ("metadata not json", lambda: arrays(metadata=np.array("{nope")), "'metadata' is not valid JSON"),
    ("metadata schema", lambda: arrays(metadata=meta_with(parameters=-1)), "metadata.parameters"),
    ("other protocol", lambda: arrays(metadata=meta_with(protocol="paper")), "made for protocol 'paper'"),
    ("other split", lambda: arrays(metadata=meta_with(split="cross-building")), "metadata.split is 'cross-building'"),
    ("other set", lambda: arrays(metadata=meta_with(set="val")), "metadata.set is 'val'"),
    ("samples alone", lambda: arrays(samples=np.zeros((6, 2, 15, 18, 3), np.float32)), "come together"),
    ("prob not summing to 1", lambda: arrays(samples=np.zeros((6, 2, 15, 18, 3), np.float32),
                                             prob=np.full((6, 2), 0.4, np.float32)), "sums to 0.8000"),
    ("negative prob", lambda: arrays(samples=np.zeros((6, 2, 15, 18, 3), np.float32),
                                     prob=np.array([[1.5, -0.5]] * 6, np.float32)), "non-negative"),
]  # fmt: skip


@pytest.mark.parametrize(("name", "make", "expected"), CASES, ids=[c[0] for c in CASES])
def test_bad_file(tmp_path: Path, name: str, make: Callable[[], dict[str, np.ndarray]], expected: str) -> None:
    path = write(tmp_path, make())
    with pytest.raises(SubmissionError) as info:
        load(path)
    message = str(info.value)
    assert expected in message and message.startswith(str(path)) and "\n" not in message


def test_path_only_file_is_allowed(tmp_path: Path) -> None:
    j = J.copy()
    j[:, :, :17] = np.nan
    assert load(write(tmp_path, arrays(joints=j))).path_only


def test_pickled_content_is_refused_without_unpickling(tmp_path: Path) -> None:
    path = tmp_path / "evil.npz"
    np.savez(path, window_id=IDS, joints=np.array([object()] * 6, dtype=object))
    with pytest.raises(SubmissionError, match=r"member 'joints.npy' holds Python objects \(a pickle\)"):
        load(path)


def test_an_absurd_array_header_is_refused_before_numpy_allocates_it(tmp_path: Path, sim_dataset: Path) -> None:
    """A header claiming 10^12 windows over 64 bytes of data: refused from the header (numpy would try to
    allocate 3 PB), by the validator `realim score` and the server share, as one line, exit 2 on the command line."""
    good = write(tmp_path, arrays())
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False,
                                                  "shape": (10**12, 15, 18, 3)})  # fmt: skip
    path = tmp_path / "absurd.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(path, "w") as dst:
        for info in src.infolist():
            data = header.getvalue() + bytes(64) if info.filename == "joints.npy" else src.read(info)
            dst.writestr(info.filename, data)
    with pytest.raises(SubmissionError, match=r"member 'joints.npy' declares float32 \(1000000000000, 15, 18, 3\)"):
        load(path)
    result = CliRunner().invoke(cli, ["score", str(path), "--dataset", str(sim_dataset)])
    assert result.exit_code == 2 and "declares float32 (1000000000000, 15, 18, 3)" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("content", [b"", b"garbage", b"PK\x03\x04truncated"])
def test_unreadable_file(tmp_path: Path, content: bytes) -> None:
    (tmp_path / "p.npz").write_bytes(content)
    with pytest.raises(SubmissionError, match="not a readable npz"):
        load(tmp_path / "p.npz")


def test_oversized_file_is_refused_before_loading(tmp_path: Path) -> None:
    path = write(tmp_path, arrays())
    with pytest.raises(SubmissionError, match="over the 0 MiB limit"):
        load(path, max_bytes=1000)


def test_zip_bomb_is_refused_by_its_uncompressed_size(tmp_path: Path) -> None:
    big = np.zeros((4000, 15, 18, 3), np.float32)  # compresses to almost nothing
    path = write(tmp_path, arrays(samples=big))
    assert path.stat().st_size < 200_000
    with pytest.raises(SubmissionError, match="MiB limit"):
        load(path, max_bytes=2_000_000)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SubmissionError, match="prediction file is missing"):
        load(tmp_path / "nope.npz")

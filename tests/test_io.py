import hashlib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from realim.errors import FormatError, OutputExistsError
from realim.io import (
    atomic_dir,
    atomic_file,
    read_json,
    read_npz,
    read_shipped_or_file,
    sha256_file,
    shipped_names,
    write_npz,
)
from realim.typing import NDArrayFloat


def test_write_npz_is_byte_reproducible_and_numpy_readable(tmp_path: Path) -> None:
    arrays: dict[str, NDArrayFloat] = {"b": np.arange(10, dtype=np.float32), "a": np.eye(3)}
    write_npz(tmp_path / "1.npz", arrays)
    write_npz(tmp_path / "2.npz", arrays)
    assert (tmp_path / "1.npz").read_bytes() == (tmp_path / "2.npz").read_bytes()
    with np.load(tmp_path / "1.npz", allow_pickle=False) as npz:
        assert np.array_equal(npz["b"], arrays["b"]) and npz["a"].dtype == np.float64


def test_write_npz_refuses_object_arrays(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="dtype object"):
        write_npz(tmp_path / "x.npz", {"o": np.array([{"a": 1}], dtype=object)})


def test_read_npz_never_unpickles(tmp_path: Path) -> None:
    np.savez(tmp_path / "evil.npz", o=np.array([{"a": 1}], dtype=object))
    with pytest.raises(FormatError, match="pickled objects"):
        read_npz(tmp_path / "evil.npz")


@pytest.mark.parametrize(("content", "match"), [(None, "missing"), (b"not a zip", "not a readable npz")])
def test_read_npz_bad_files(tmp_path: Path, content: bytes | None, match: str) -> None:
    path = tmp_path / "x.npz"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(FormatError, match=match):
        read_npz(path)


def test_read_npz_truncated(tmp_path: Path) -> None:
    write_npz(tmp_path / "x.npz", {"a": np.arange(1000.0)})
    raw = (tmp_path / "x.npz").read_bytes()
    (tmp_path / "x.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(FormatError, match="not a readable npz"):
        read_npz(tmp_path / "x.npz")
    assert zipfile.is_zipfile(tmp_path / "x.npz") is False


def test_atomic_dir_leaves_nothing_on_failure(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt), atomic_dir(out) as tmp:
        (tmp / "half.txt").write_text("x")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_atomic_dir_refuses_existing_and_keeps_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    with pytest.raises(OutputExistsError, match="exists already, not overwriting"), atomic_dir(out):
        pass
    assert (out / "keep.txt").read_text() == "precious"


def test_atomic_file_appears_only_on_success(tmp_path: Path) -> None:
    out = tmp_path / "f.json"
    with pytest.raises(RuntimeError), atomic_file(out) as tmp:
        tmp.write_text("{}")
        raise RuntimeError
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with atomic_file(out) as tmp:
        tmp.write_text("{}")
    assert read_json(out) == {}


def test_sha256_file(tmp_path: Path) -> None:
    (tmp_path / "a").write_bytes(b"abc" * 1000)
    assert sha256_file(tmp_path / "a", chunk=7) == hashlib.sha256(b"abc" * 1000).hexdigest()


def test_read_json_reports_position(tmp_path: Path) -> None:
    (tmp_path / "a.json").write_text('{"a": 1,\n "b": }')
    with pytest.raises(FormatError, match=r"a.json: not valid JSON \(line 2"):
        read_json(tmp_path / "a.json")


def test_shipped_documents_by_name_or_files_by_path(tmp_path: Path) -> None:
    doc, where = read_shipped_or_file("realim-v1", "realim.benchmark.protocols", "protocol")
    assert doc["name"] == "realim-v1" and where == "protocol 'realim-v1'"
    assert "realim-v1" in shipped_names("realim.benchmark.protocols") and "paper" in shipped_names(
        "realim.benchmark.protocols"
    )
    mine = tmp_path / "mine.json"
    mine.write_text('{"name": "mine"}')
    assert read_shipped_or_file(mine, "realim.benchmark.protocols", "protocol") == ({"name": "mine"}, str(mine))
    with pytest.raises(
        FormatError, match=r"no protocol 'nope': not a shipped protocol \(eth-ucy, paper, realim-v1\) nor a file"
    ):
        read_shipped_or_file("nope", "realim.benchmark.protocols", "protocol")
    mine.write_text("{broken")
    with pytest.raises(FormatError, match=r"mine\.json"):
        read_shipped_or_file(mine, "realim.benchmark.protocols", "protocol")

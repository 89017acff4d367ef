"""`realim convert-batch` on a real local Dask cluster of two worker processes (and `realim convert --jobs`).

The recordings are the session's small simulated "formats" recording under several sequence ids (its folder
linked, or its MCAP named as bags); the reference is serial `realim convert` of each, byte for byte.
"""

import os
import re
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
import yaml
from click.testing import CliRunner, Result
from distributed import Client, LocalCluster, Scheduler
from distributed.diagnostics.plugin import SchedulerPlugin
from raw_recordings import SEQ, empty_bag, recording, rig_of

from realim.cli import cli
from realim.cli.convert_batch import convert_to_dataset, dataset_splits
from realim.converters import cluster as cluster_module
from realim.converters.batch import find_recording, read_recordings
from realim.format.dataset import open_dataset
from realim.format.validate import validate_path
from realim.raw.rig import rig_to_dict

# id -> (building, actor, how the list names it: "folder" or "mcap")
RECORDINGS = {
    "ha_f1_seq1": ("ha", "a01", "folder"),
    "hb_f2_seq1": ("hb", "a02", "mcap"),
    "hb_f2_seq2": ("hb", "a01", "folder"),
}


def _invoke(*args: str | Path) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under a folder by its relative path, with its bytes."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _no_leftovers(parent: Path, keep: set[str]) -> None:
    """Nothing in `parent` but `keep`: no partial or staging folder was left behind."""
    assert {p.name for p in parent.iterdir()} == keep


@pytest.fixture(scope="module")
def batch_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with the rig file, one recording folder per "folder" entry (links to the recording's files)."""
    rec = recording(tmp_path_factory, "formats")
    folder = tmp_path_factory.mktemp("batch")
    (folder / "rig.yaml").write_text(yaml.safe_dump(rig_to_dict(rig_of("formats"))), encoding="utf-8")
    for seq_id, (_, _, how) in RECORDINGS.items():
        if how == "folder":
            (folder / seq_id).mkdir()
            for p in rec.iterdir():
                (folder / seq_id / p.name).symlink_to(p)
    return folder


def _entry(seq_id: str, folder: Path, rec: Path) -> dict[str, Any]:
    building, actor, how = RECORDINGS[seq_id]
    where = (
        {"folder": seq_id}
        if how == "folder"
        else {"bags": [str(rec / f"{SEQ}.mcap")], "rtabmap": str(rec / f"{SEQ}.db")}
    )
    return {"id": seq_id, **where, "building": building, "actor": actor}


def _write_list(path: Path, entries: list[dict[str, Any]], **top: Any) -> Path:
    doc = {"defaults": {"rig": "rig.yaml"}, **top, "recordings": entries}
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def recordings_yaml(batch_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The list of the three recordings."""
    rec = recording(tmp_path_factory, "formats")
    return _write_list(batch_dir / "recordings.yaml", [_entry(i, batch_dir, rec) for i in RECORDINGS], name="lab")


@pytest.fixture(scope="module")
def serial(batch_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Each recording converted by serial `realim convert` (the reference)."""
    rec = recording(tmp_path_factory, "formats")
    out = tmp_path_factory.mktemp("serial")
    done = {}
    for seq_id, (building, actor, how) in RECORDINGS.items():
        inputs, db = (
            find_recording(batch_dir / seq_id) if how == "folder" else ([rec / f"{SEQ}.mcap"], rec / f"{SEQ}.db")
        )
        result = _invoke(
            "convert", *inputs, "--rtabmap", db, "-o", out / seq_id, "--id", seq_id, "--building", building,
            "--actor", actor, "--rig", batch_dir / "rig.yaml", "--quiet",
        )  # fmt: skip
        assert result.exit_code == 0, result.output
        done[seq_id] = out / seq_id
    return done


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    """A real local cluster of two worker processes (each under a nanny that restarts it when it dies)."""
    with LocalCluster(  # type: ignore[no-untyped-call]  # distributed leaves its constructors unannotated
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as c:
        yield c


def test_batch_equals_serial_convert_byte_for_byte(
    recordings_yaml: Path, serial: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "lab"
    result = _invoke("convert-batch", recordings_yaml, "-o", out, "--workers", "2", "--quiet")
    assert result.exit_code == 0, result.output
    assert sorted(line for line in result.stdout.splitlines() if line.startswith("converted")) == sorted(
        f"converted {i}" for i in RECORDINGS
    )
    assert validate_path(out) == []
    ds = open_dataset(out)
    assert (ds.name, ds.sequence_ids) == ("lab", list(RECORDINGS))  # the list's order, not the finishing order
    for seq_id in RECORDINGS:
        assert _tree(out / seq_id) == _tree(serial[seq_id]), seq_id
    assert [e["building"] for e in ds.manifest["sequences"]] == [b for b, _, _ in RECORDINGS.values()]
    assert set(ds.split_names) == {"default", "cross-building"}
    cross = ds.split("cross-building")
    held_out = {ds.manifest["sequences"][ds.sequence_ids.index(i)]["building"] for i in cross.sets["test"]}
    assert len(held_out) == 1 and not held_out & {
        ds.manifest["sequences"][ds.sequence_ids.index(i)]["building"] for i in cross.sets["train"]
    }
    _no_leftovers(tmp_path, {"lab"})
    _no_leftovers(out, {*RECORDINGS, "dataset.json", "splits"})


class _Runs(SchedulerPlugin):
    """Records which worker each task was sent to, and which one finished it (the scheduler runs in this process)."""

    def __init__(self, scheduler: Scheduler) -> None:
        self.scheduler = scheduler
        self.sent_to: list[tuple[str, str]] = []  # (key, worker)
        self.finished_on: list[tuple[str, str]] = []

    def transition(self, key: Any, start: str, finish: str, *args: Any, **kwargs: Any) -> None:
        ts = self.scheduler.tasks.get(key)
        if finish == "processing" and ts is not None and ts.processing_on is not None:
            self.sent_to.append((str(key), ts.processing_on.address))
        if finish == "memory" and "worker" in kwargs:
            self.finished_on.append((str(key), str(kwargs["worker"])))


def _wait_for_processing(client: Client, prefix: str, timeout_s: float = 120.0) -> str:
    """The address of a worker running a task whose key starts with `prefix` (polls the scheduler)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for worker, keys in client.processing().items():  # type: ignore[no-untyped-call]
            if any(str(k).startswith(prefix) for k in keys):
                return str(worker)
        time.sleep(0.02)
    msg = f"no task {prefix}* started within {timeout_s} s"
    raise AssertionError(msg)


def test_a_worker_killed_during_a_task_reruns_it_elsewhere(
    cluster: LocalCluster, recordings_yaml: Path, serial: dict[str, Path], tmp_path: Path
) -> None:
    listing = read_recordings(recordings_yaml, keyframes=150)
    out = tmp_path / "lab"
    scheduler = cluster.scheduler
    assert isinstance(scheduler, Scheduler)  # a local cluster's scheduler runs in this process
    runs = _Runs(scheduler)
    scheduler.add_plugin(runs, name="test-runs")
    try:
        with Client(cluster) as client, ThreadPoolExecutor(1) as pool:  # type: ignore[no-untyped-call]
            batch = pool.submit(
                convert_to_dataset,
                listing,
                out,
                scheduler=cluster.scheduler_address,
                workers=1,
                keep_going=False,
                progress=False,
            )
            victim = _wait_for_processing(client, "convert-hb_f2_seq1")
            pid = client.run(os.getpid, workers=[victim])[victim]  # the scheduler's worker info has no pid
            os.kill(pid, signal.SIGKILL)
            outcomes = batch.result(timeout=300)
    finally:
        scheduler.remove_plugin(name="test-runs")
    assert [o.error for o in outcomes] == [None, None, None]
    sent = [w for k, w in runs.sent_to if k.startswith("convert-hb_f2_seq1")]
    finished = [w for k, w in runs.finished_on if k.startswith("convert-hb_f2_seq1")]
    assert sent[0] == victim and len(sent) == 2 and finished == [sent[1]] and sent[1] != victim, runs.sent_to
    assert validate_path(out) == []
    assert open_dataset(out).sequence_ids == list(RECORDINGS)
    _no_leftovers(out, {*RECORDINGS, "dataset.json", "splits"})  # the killed attempt was discarded
    for seq_id in RECORDINGS:
        assert _tree(out / seq_id) == _tree(serial[seq_id]), seq_id


@pytest.fixture(scope="module")
def with_bad(batch_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A list of one good recording and one whose bag holds no messages (it fails on its worker)."""
    rec = recording(tmp_path_factory, "formats")
    empty_bag(batch_dir / "empty.bag", rig_of("formats"))
    bad = {"id": "hx_f9_seq9", "bags": ["empty.bag"], "rtabmap": str(rec / f"{SEQ}.db")}
    return _write_list(batch_dir / "with_bad.yaml", [_entry("ha_f1_seq1", batch_dir, rec), bad])


def test_a_failed_recording_stops_the_batch_and_writes_nothing(
    cluster: LocalCluster, with_bad: Path, tmp_path: Path
) -> None:
    result = _invoke("convert-batch", with_bad, "-o", tmp_path / "lab", "--scheduler", cluster.scheduler_address)
    assert result.exit_code == 2, result.output
    assert re.search(
        r"^failed hx_f9_seq9: .*empty.bag: topic .* has no messages; the recording is empty", result.stdout, re.M
    )
    assert re.fullmatch(
        r"realim: error: 1 of 2 recordings failed: hx_f9_seq9 \(.*the recording is empty\)(, 1 cancelled)?; "
        r"nothing written at .*lab; fix it or pass --keep-going to write the others\n",
        result.stderr.split("\n", result.stderr.count("\n") - 1)[-1],  # after the progress bar's lines
    )
    _no_leftovers(tmp_path, set())


def test_keep_going_writes_the_others_and_lists_the_failed(
    cluster: LocalCluster, with_bad: Path, serial: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "lab"
    args = ("convert-batch", with_bad, "-o", out, "--scheduler", cluster.scheduler_address, "--keep-going", "--quiet")
    result = _invoke(*args)
    assert result.exit_code == 1, result.output
    assert "converted ha_f1_seq1\n" in result.stdout and "failed hx_f9_seq9: " in result.stdout
    assert re.fullmatch(
        r"realim: 1 of 2 recordings failed: hx_f9_seq9 \(.*the recording is empty\); the dataset holds the others\n",
        result.stderr,
    )
    assert validate_path(out) == []
    ds = open_dataset(out)
    assert ds.sequence_ids == ["ha_f1_seq1"] and _tree(out / "ha_f1_seq1") == _tree(serial["ha_f1_seq1"])
    [failed] = ds.manifest["source"]["failed"]
    assert failed["id"] == "hx_f9_seq9" and failed["error"].endswith("has no messages; the recording is empty")
    _no_leftovers(tmp_path, {"lab"})
    again = _invoke(*args)
    assert again.exit_code == 2 and again.stderr.endswith(
        "exists already, not overwriting; choose another output or remove it\n"
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("recordings: [\n", r"not valid YAML \(expected .* at line 2\)"),
        ("recordings: []\n", r"recordings: \[\] should be non-empty"),
        ("recordings:\n  - folder: ha_f1_seq1\n", r"recordings\[0\]: 'id' is a required property"),
        ("recordings:\n  - {id: a b, folder: ha_f1_seq1}\n", r"recordings\[0\].id: 'a b' does not match"),
        (
            "recordings:\n  - {id: a, folder: ha_f1_seq1, colour: 1}\n",
            r"recordings\[0\]: Additional properties are not allowed \('colour' was unexpected\)",
        ),
        (
            "recordings:\n  - {id: a, folder: ha_f1_seq1, bags: [x.bag], rtabmap: x.db}\n",
            r"recordings\[0\]: give either 'folder', or 'bags' and 'rtabmap'",
        ),
        (
            "recordings:\n  - {id: a, bags: [x.bag]}\n",
            r"recordings\[0\]: give either 'folder', or 'bags' and 'rtabmap'",
        ),
        (
            "recordings:\n  - {id: a, folder: ha_f1_seq1}\n  - {id: a, folder: hb_f2_seq2}\n",
            r"recordings\[1\]: id 'a' is also recordings\[0\]'s; ids must be unique",
        ),
        (
            "recordings:\n  - {id: a, folder: nowhere}\n",
            r"recordings\[0\] \(a\): nowhere not found \(looked at .*nowhere\)",
        ),
        (
            "recordings:\n  - {id: a, folder: .}\n",
            r"recordings\[0\] \(a\): .*: expected one rtabmap .db in the recording",
        ),
        (
            "recordings:\n  - {id: a, folder: ha_f1_seq1, rig: nosuch}\n",
            r"recordings\[0\] \(a\): no rig profile 'nosuch'",
        ),
    ],
)
def test_a_malformed_list_is_refused_in_one_line(batch_dir: Path, tmp_path: Path, text: str, message: str) -> None:
    listing = batch_dir / f"bad-{uuid.uuid4().hex[:8]}.yaml"
    listing.write_text(text, encoding="utf-8")
    result = _invoke("convert-batch", listing, "-o", tmp_path / "lab", "--workers", "1")
    assert result.exit_code == 2
    assert re.fullmatch(rf"realim: error: {re.escape(str(listing))}: {message}.*\n", result.stderr), result.stderr
    _no_leftovers(tmp_path, set())


def test_workers_and_scheduler_are_exclusive(recordings_yaml: Path, tmp_path: Path) -> None:
    result = _invoke(
        "convert-batch", recordings_yaml, "-o", tmp_path / "x", "--workers", "2", "--scheduler", "tcp://h:1"
    )
    assert result.exit_code == 2 and "--workers sizes the local cluster" in result.stderr


def test_convert_jobs_runs_recording_folders_on_a_local_cluster(
    batch_dir: Path, serial: dict[str, Path], tmp_path: Path
) -> None:
    folders = [batch_dir / i for i, (_, _, how) in RECORDINGS.items() if how == "folder"]
    out = tmp_path / "seqs"
    result = _invoke(
        "convert", *folders, "-o", out, "--jobs", "2", "--rig", batch_dir / "rig.yaml", "--actor", "a01", "--quiet"
    )
    assert result.exit_code == 0, result.output
    assert sorted(line for line in result.stdout.splitlines() if line.startswith("wrote")) == [
        f"wrote {out / f.name}" for f in folders
    ]
    _no_leftovers(out, {f.name for f in folders})
    for f in folders:
        assert _tree(out / f.name) == _tree(serial[f.name]), f.name


def test_ctrl_c_leaves_nothing(recordings_yaml: Path, tmp_path: Path) -> None:
    out = tmp_path / "lab"
    command = [sys.executable, "-m", "realim", "convert-batch", str(recordings_yaml), "-o", str(out), "--workers", "1"]
    # its own process group, as a shell's job: Ctrl-C in a terminal reaches the command and its cluster's processes
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".lab.partial-*/.attempts/*/*")):  # a task has started converting
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    # one line of realim's; no traceback from the workers (they ignore SIGINT: the command stops them in order)
    assert "realim: interrupted; nothing half-written was left behind" in stderr.splitlines(), stderr
    assert "Traceback" not in stderr, stderr
    _no_leftovers(tmp_path, set())


def test_a_bad_scheduler_address_is_one_line(
    recordings_yaml: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    result = _invoke("convert-batch", recordings_yaml, "-o", tmp_path / "lab", "--scheduler", "head-node")
    assert result.exit_code == 2
    assert re.fullmatch(
        r"realim: error: --scheduler head-node: not a scheduler address \(.*\); give one such as tcp://head:8786\n",
        result.stderr,
    )
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(cluster_module, "CONNECT_TIMEOUT_S", 1)
    result = _invoke("convert-batch", recordings_yaml, "-o", tmp_path / "lab", "--scheduler", f"tcp://127.0.0.1:{port}")
    assert result.exit_code == 2
    assert re.fullmatch(
        rf"realim: error: --scheduler tcp://127.0.0.1:{port}: no Dask scheduler answered within 1 s; start one with "
        r"`dask scheduler` \(docs/convert.md\), or leave out --scheduler for a local cluster\n",
        result.stderr,
    )
    _no_leftovers(tmp_path, set())


def test_workers_of_another_realim_version_are_refused(
    cluster: LocalCluster, recordings_yaml: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(cluster_module, "__version__", "9.9.9")  # this client, as if upgraded
    result = _invoke("convert-batch", recordings_yaml, "-o", tmp_path / "lab", "--scheduler", cluster.scheduler_address)
    assert result.exit_code == 2
    assert re.fullmatch(
        r"realim: error: Dask worker tcp://\S+ runs realim \S+, this client 9.9.9; install one version everywhere\n",
        result.stderr,
    )
    _no_leftovers(tmp_path, set())


def test_the_splits_of_a_converted_dataset() -> None:
    real_im = {"kl_f2_seq1": "kl", "kl_f4_seq2": "kl", "me_f2_seq1": "me", "me_f2_seq2": "me", "op_seq3": "op"}
    splits = {s.name: s for s in dataset_splits(real_im, seed=0)}
    assert list(splits) == ["default", "cross-building", "authors"]
    assert splits["authors"].sets["test"] == ("me_f2_seq1",)
    test_buildings = {real_im[i] for i in splits["cross-building"].sets["test"]}
    assert test_buildings and not test_buildings & {real_im[i] for i in splits["cross-building"].sets["train"]}
    assert [s.name for s in dataset_splits({"ha_f1_seq1": "ha", "ha_f1_seq2": "ha"}, seed=0)] == ["default"]

"""A minimal viser client over the websocket: sees exactly what a browser receives, without a browser.

Tests and benchmarks use it to check which scene nodes arrive, what a timeline step sends, and how many bytes.
Wire format of viser 1.1 (viser/infra/_infra.py `_message_producer`): each websocket frame is
`[u64 msgpack size][u64 compressed size][zstd(msgpack)][8-byte aligned raw buffers]`; the msgpack holds
`messages`, each array replaced by `{"__binary_index": i, "dtype": ...}` pointing into the raw buffers.
"""

import time
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np
import viser
import zstandard
from websockets.sync.client import ClientConnection, connect

__all__ = ["Frame", "Probe", "Recording", "decode_frame", "decode_recording", "gui_uuid", "node_updates", "nodes_added"]


@dataclass(frozen=True)
class Frame:
    """One websocket frame from the server.

    Attributes:
        nbytes: size on the wire, bytes.
        messages: the decoded messages (dicts with a "type"), arrays as numpy views.
    """

    nbytes: int
    messages: list[dict[str, Any]]


def _resolve(obj: Any, buffers: list[np.ndarray]) -> Any:
    """Replace binary placeholders by numpy arrays, recursively."""
    if isinstance(obj, dict):
        if "__binary_index" in obj and "dtype" in obj:
            return buffers[obj["__binary_index"]].view(np.dtype(obj["dtype"]))
        return {k: _resolve(v, buffers) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_resolve(v, buffers) for v in obj]
    return obj


def decode_frame(raw: bytes) -> Frame:
    """Decode one websocket frame of viser's wire format."""
    inner_size = int.from_bytes(raw[:8], "little")
    packed_size = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + packed_size], max_output_size=inner_size)
    payload = msgspec.msgpack.decode(inner)
    buffers, offset = [], 16 + packed_size
    for length in payload["binaryBufferLengths"]:
        offset += -offset % 8
        buffers.append(np.frombuffer(raw, dtype=np.uint8, count=length, offset=offset))
        offset += length
    return Frame(nbytes=len(raw), messages=_resolve(payload["messages"], buffers))


@dataclass
class Probe:
    """A connected client; `receive` collects frames, `messages` keeps every message seen.

    Use `Probe.open(url)`; close with `close()` or as a context manager.
    """

    connection: ClientConnection
    frames: list[Frame] = field(default_factory=list)

    @classmethod
    def open(cls, url: str, *, timeout_s: float = 10.0) -> "Probe":
        """Connect to a viser server's page address (http://host:port/) as a browser would."""
        ws_url = url.replace("http://", "ws://", 1)
        conn = connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=timeout_s)  # type: ignore[list-item]
        return cls(conn)

    def __enter__(self) -> "Probe":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the connection."""
        self.connection.close()

    def send(self, message: Any) -> None:
        """Send a viser message (client -> server), e.g. `viser._messages.ViewerCameraMessage`."""
        self.connection.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def announce_camera(self, *, look_at: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Report a camera, as a browser does on load; viser counts a client as connected only after it."""
        from viser import _messages

        self.send(
            _messages.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0), position=(3.0, 3.0, 3.0), fov=1.0, near=0.01, far=1000.0,
                image_height=720, image_width=1280, look_at=look_at, up_direction=(0.0, 0.0, 1.0),
            )
        )  # fmt: skip

    def receive(self, *, quiet_s: float = 0.3, timeout_s: float = 20.0) -> list[Frame]:
        """Frames until the server has been silent for `quiet_s` (or `timeout_s` passed)."""
        got: list[Frame] = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                raw = self.connection.recv(timeout=quiet_s)
            except TimeoutError:
                break
            if isinstance(raw, bytes):
                got.append(decode_frame(raw))
        self.frames.extend(got)
        return got

    def receive_until(self, predicate: Any, *, timeout_s: float = 20.0) -> list[Frame]:
        """Frames until one holds a message for which `predicate(message)` is true (or the timeout)."""
        got: list[Frame] = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                raw = self.connection.recv(timeout=max(deadline - time.monotonic(), 0.01))
            except TimeoutError:
                break
            if isinstance(raw, bytes):
                frame = decode_frame(raw)
                got.append(frame)
                if any(predicate(m) for m in frame.messages):
                    break
        self.frames.extend(got)
        return got

    @property
    def messages(self) -> list[dict[str, Any]]:
        """Every message received so far, in order."""
        return [m for f in self.frames for m in f.messages]


def nodes_added(messages: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Scene nodes created by a list of messages: name -> creation message (the latest one per name)."""
    return {m["name"]: m for m in messages if "name" in m and "props" in m and m["type"].endswith("Message")}


def node_updates(messages: list[dict[str, Any]], name: str) -> list[dict[str, Any]]:
    """Property updates (`SceneNodeUpdateMessage.updates`) of one scene node, in order."""
    return [m["updates"] for m in messages if m["type"] == "SceneNodeUpdateMessage" and m["name"] == name]


def gui_uuid(messages: list[dict[str, Any]], label: str) -> str:
    """The uuid of the GUI input (not folder) with a label.

    Raises:
        KeyError: no such element was sent.
    """
    for m in messages:
        is_input = m["type"].startswith("Gui") and m["type"] != "GuiFolderMessage"
        if is_input and isinstance(m.get("props"), dict) and m["props"].get("label") == label:
            return str(m["uuid"])
    msg = f"no GUI element labelled {label!r} among {len(messages)} messages"
    raise KeyError(msg)


@dataclass(frozen=True)
class Recording:
    """A decoded static export (`.viser`, or the scene embedded in an exported `.html`).

    Attributes:
        duration_s: length of the recorded timeline, seconds.
        viser_version: the viser version that wrote it (players check it).
        messages: (time in seconds, message) pairs in playback order, arrays as numpy views.
    """

    duration_s: float
    viser_version: str
    messages: list[tuple[float, dict[str, Any]]]


_EMBED_KEY = 'window.__VISER_EMBED_DATA__="'


def decode_recording(data: bytes) -> Recording:
    """Decode viser 1.1's recording format: `[u64 size] zstd([u64 msgpack size][msgpack][aligned buffers])`.

    `data` is a `.viser` file's bytes or an exported `.html` page (its embedded base64 recording is used).
    """
    import base64

    if data.lstrip()[:1] == b"<":
        text = data.decode("utf-8")
        start = text.index(_EMBED_KEY) + len(_EMBED_KEY)
        data = base64.b64decode(text[start : text.index('"', start)])
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=int.from_bytes(data[:8], "little"))
    size = int.from_bytes(inner[:8], "little")
    payload = msgspec.msgpack.decode(inner[8 : 8 + size])
    buffers, offset = [], 8 + size
    for length in payload["binaryBufferLengths"]:
        offset += -offset % 8
        buffers.append(np.frombuffer(inner, dtype=np.uint8, count=length, offset=offset))
        offset += length
    messages = [(float(t), _resolve(m, buffers)) for t, m in payload["messages"]]
    return Recording(float(payload["durationSeconds"]), str(payload["viserVersion"]), messages)

"""Reading recordings: ROS1 bags, rosbag2 folders and MCAP files, read-only, streamed with bounded memory.

- ROS1 `.bag` files open through rosbags' AnyReader, one file at a time (each bag's own type definitions, so
  a type that changed between bags still decodes); split recordings are merged in receive-time order.
- rosbag2 folders (sqlite3 or MCAP storage) open through AnyReader; plain `.mcap` files (ROS 1 or ROS 2
  profile) through the mcap library; types come from the definitions stored in the files.
- An unindexed bag (`.bag.active`: the recorder was killed) or a truncated one is refused with one line; the
  opt-in tolerant scan reads it record by record up to the first damaged record, never writing to it.

`Recording.stamped` streams messages in header-stamp order (a min-heap over a sliding window of receive
time), which is what fusing topics needs; `Recording.messages` keeps receive order.
"""

import bz2
import heapq
import itertools
import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from enum import StrEnum, unique
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final, NamedTuple, Self

from realim.errors import ConvertError
from realim.raw.rosmsgs import TFMESSAGE, RosVersion, normalize_msgtype, typestore_from_definitions

__all__ = ["REORDER_WINDOW_S", "BagKind", "Message", "Recording", "TopicInfo", "classify"]

REORDER_WINDOW_S: Final = 1.0
_MAGIC: Final = b"#ROSBAG V2.0\n"
_OP_MSG, _OP_BAG, _OP_INDEX, _OP_CHUNK, _OP_CHUNK_INFO, _OP_CONN = 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
_HEADER_TYPE: Final = "std_msgs/msg/Header"
# A lazily read message keeps this many leading bytes: a ROS 1 header's seq and stamp, a TFMessage's first one.
_LAZY_PREFIX: Final = 16
_FIRST_READ: Final = 1024  # one positioned read covers a record's header and most small messages whole


class _Raw(NamedTuple):
    """A message as a source yields it (see `_Source.messages`)."""

    topic: str
    msgtype: str
    bag_ns: int
    data: bytes
    offset: int = -1
    size: int = 0


@unique
class BagKind(StrEnum):
    """Container format of a recording file."""

    ROS1 = "ros1"
    ROS2 = "ros2"
    MCAP = "mcap"


class Message(NamedTuple):
    """One recorded message, still serialised.

    Attributes:
        topic: topic name.
        msgtype: normalised type name, e.g. "sensor_msgs/msg/Imu".
        bag_ns: receive (log) time, ns.
        stamp_ns: header stamp, ns (the first transform's for tf2_msgs/TFMessage; bag_ns without a header).
        seq: header.seq (ROS 1), -1 when unknown.
        data: serialised bytes (ROS 1 or CDR); of a message read lazily, only its first bytes (the header's
            seq and stamp): `Recording.payload` reads the rest.
        source: index of the file it came from in `Recording.files`.
        offset: where a lazily read message's bytes start in its file, -1 when `data` holds them all.
        size: how many bytes it has (lazily read messages).
    """

    topic: str
    msgtype: str
    bag_ns: int
    stamp_ns: int
    seq: int
    data: bytes
    source: int
    offset: int = -1
    size: int = 0


@dataclass
class TopicInfo:
    """A topic of a recording: type, message count (summed over files), serialisation."""

    name: str
    msgtype: str
    count: int
    ros: RosVersion


def classify(path: Path) -> BagKind:
    """Which container a path holds.

    Raises:
        ConvertError: missing, or not a bag, rosbag2 folder or MCAP file.
    """
    if not path.exists():
        msg = f"{path}: recording file is missing"
        raise ConvertError(msg)
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return BagKind.ROS2
        msg = f"{path}: folder is not a rosbag2 recording (no metadata.yaml)"
        raise ConvertError(msg)
    if path.name.endswith((".bag", ".bag.active")):
        return BagKind.ROS1
    if path.suffix == ".mcap":
        return BagKind.MCAP
    with path.open("rb") as f:
        head = f.read(13)
    if head == _MAGIC:
        return BagKind.ROS1
    msg = f"{path}: not a ROS bag (.bag), rosbag2 folder or MCAP file"
    raise ConvertError(msg)


class _Source:
    """One file or folder: topics, a typestore, and messages in receive order."""

    ros: RosVersion
    topics: dict[str, TopicInfo]
    store: Any
    warnings: list[str]

    def messages(self, topics: set[str], lazy: set[str]) -> Iterator[_Raw]:
        """(topic, msgtype, bag_ns, data, offset, size) of the chosen topics, in receive order.

        Messages of `lazy` topics may come as their first `_LAZY_PREFIX` bytes and where the rest lies (offset
        into the file, size); sources that cannot seek to a message give all bytes and offset -1.
        """
        raise NotImplementedError

    def payload(self, offset: int, size: int) -> bytes:
        """The bytes of a lazily read message (thread-safe: positioned reads)."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the file."""

    def deserialize(self, data: bytes, msgtype: str) -> Any:
        """Decode a message with this file's own type definitions.

        Raises:
            ConvertError: the bytes do not decode as that type.
        """
        try:
            if self.ros is RosVersion.ROS1:
                return self.store.deserialize_ros1(data, msgtype)
            return self.store.deserialize_cdr(data, msgtype)
        except Exception as err:  # rosbags raises several error types for malformed data
            msg = f"a {msgtype} message does not decode ({err}); the recording is corrupt"
            raise ConvertError(msg) from err


class _AnySource(_Source):
    """A ROS1 bag or rosbag2 folder through rosbags' AnyReader."""

    def __init__(self, path: Path, kind: BagKind) -> None:
        from rosbags.highlevel import AnyReader, AnyReaderError

        self.path, self.warnings = path, []
        self.ros = RosVersion.ROS1 if kind is BagKind.ROS1 else RosVersion.ROS2
        if path.name.endswith(".active"):
            msg = (
                f"{path}: bag is not indexed (the recorder did not finish it); run `rosbag reindex` on a copy, "
                "or pass --tolerant to scan it as it is"
            )
            raise ConvertError(msg)
        try:
            self.reader = AnyReader([path])
            self.reader.open()
        except (AnyReaderError, OSError, struct.error, ValueError, KeyError) as err:
            raise ConvertError(_reader_message(path, err)) from err
        self.store = self.reader.typestore
        self.topics = {}
        for c in self.reader.connections:
            info = self.topics.setdefault(c.topic, TopicInfo(c.topic, c.msgtype, 0, self.ros))
            info.count += c.msgcount
        self.fd = os.open(path, os.O_RDONLY) if path.is_file() else -1

    def _direct(self) -> Any:
        """The ROS1 bag's rosbags reader when every chunk is uncompressed (messages then sit at known offsets)."""
        from rosbags.rosbag1.reader import Reader, decompressors

        bag = self.reader.readers[0]
        if self.fd < 0 or not isinstance(bag, Reader):
            return None
        plain = decompressors["none"]
        return bag if all(c.decompressor is plain for c in bag.chunks.values()) else None

    def messages(self, topics: set[str], lazy: set[str]) -> Iterator[_Raw]:
        """Messages of the chosen topics in receive order."""
        from rosbags.highlevel import AnyReaderError

        conns = [c for c in self.reader.connections if c.topic in topics]
        if not conns:
            return
        bag = self._direct()
        try:
            if bag is not None:
                yield from self._records(bag, conns, lazy)
                return
            for conn, t, data in self.reader.messages(connections=conns):
                yield _Raw(conn.topic, conn.msgtype, t, data)
        except (AnyReaderError, OSError, struct.error, ValueError, KeyError, EOFError) as err:
            raise ConvertError(_reader_message(self.path, err)) from err

    def _records(self, bag: Any, conns: list[Any], lazy: set[str]) -> Iterator[_Raw]:
        """Message records read in place through the bag's index (as rosbags orders them: time, chunk, offset).

        Only the chosen messages' bytes are read, not the chunks around them, and of lazy topics only the first
        bytes: the rest of a 0.5 MB depth image is read when (and if) it is needed.
        """
        by_id = {c.id: c for c in conns}
        for entry in heapq.merge(*(bag.indexes[c.id] for c in conns)):
            pos = bag.chunks[entry.chunk_pos].datapos + entry.offset
            while True:  # connection records may precede the message at its index offset
                head = os.pread(self.fd, _FIRST_READ, pos)
                if len(head) < 8:
                    msg = f"record at byte {pos} cut short"
                    raise EOFError(msg)
                (hlen,) = struct.unpack_from("<I", head, 0)
                if len(head) < hlen + 8:
                    head = os.pread(self.fd, hlen + 8, pos)
                fields = _fields(head[4 : 4 + hlen])
                (dlen,) = struct.unpack_from("<I", head, 4 + hlen)
                start = pos + 8 + hlen
                if fields.get("op", b"\0")[0] != _OP_CONN:
                    break
                pos = start + dlen
            if fields.get("op", b"\0")[0] != _OP_MSG:
                msg = f"expected a message record at byte {pos}"
                raise ValueError(msg)
            conn = by_id[struct.unpack("<I", fields["conn"])[0]]
            if conn.topic in lazy and dlen > _FIRST_READ:
                prefix = os.pread(self.fd, _LAZY_PREFIX, start)
                yield _Raw(conn.topic, conn.msgtype, entry.time, prefix, start, dlen)
                continue
            data = head[8 + hlen : 8 + hlen + dlen]
            if len(data) < dlen:
                data = os.pread(self.fd, dlen, start)
            if len(data) < dlen:
                msg = f"message at byte {start} cut short"
                raise EOFError(msg)
            yield _Raw(conn.topic, conn.msgtype, entry.time, data)

    def payload(self, offset: int, size: int) -> bytes:
        """The bytes of a lazily read message."""
        data = os.pread(self.fd, size, offset)
        if len(data) < size:
            raise ConvertError(_reader_message(self.path, EOFError(f"message at byte {offset} cut short")))
        return data

    def close(self) -> None:
        """Close the reader."""
        self.reader.close()
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _reader_message(path: Path, err: BaseException) -> str:
    text = str(err)
    if "not indexed" in text:
        return (
            f"{path}: bag is not indexed (the recorder did not finish it); run `rosbag reindex` on a copy, "
            "or pass --tolerant to scan it as it is"
        )
    return (
        f"{path}: cannot be read ({text or type(err).__name__}); it may be truncated or damaged; pass "
        "--tolerant to read what is intact"
    )


class _McapSource(_Source):
    """A plain MCAP file (ROS 1 or ROS 2 profile) through the mcap library."""

    def __init__(self, path: Path) -> None:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader

        self.path, self.warnings = path, []
        self.stream: IO[bytes] = path.open("rb")
        try:
            self.reader = make_reader(self.stream)
            summary = self.reader.get_summary()
        except (McapError, OSError, struct.error, ValueError) as err:
            self.stream.close()
            raise ConvertError(_reader_message(path, err)) from err
        if summary is None:
            self.stream.close()
            msg = f"{path}: MCAP file has no summary section (its writer did not finish); realim reads finished files"
            raise ConvertError(msg)
        encodings = {s.encoding for s in summary.schemas.values()}
        if encodings - {"ros1msg", "ros2msg"}:
            self.stream.close()
            msg = f"{path}: MCAP schemas are {sorted(encodings)}; realim reads ROS 1 or ROS 2 message schemas"
            raise ConvertError(msg)
        self.ros = RosVersion.ROS1 if encodings <= {"ros1msg"} else RosVersion.ROS2
        self.types = {sid: normalize_msgtype(s.name) for sid, s in summary.schemas.items()}
        self.store = typestore_from_definitions(
            {normalize_msgtype(s.name): s.data.decode() for s in summary.schemas.values()}
        )
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        self.topics = {}
        for cid, ch in summary.channels.items():
            info = self.topics.setdefault(ch.topic, TopicInfo(ch.topic, self.types[ch.schema_id], 0, self.ros))
            info.count += counts.get(cid, 0)

    def messages(self, topics: set[str], lazy: set[str]) -> Iterator[_Raw]:
        """Messages of the chosen topics in log-time order (all bytes read: `lazy` is not used)."""
        from mcap.exceptions import McapError

        wanted = [t for t in topics if t in self.topics]
        if not wanted:
            return
        try:
            for schema, channel, message in self.reader.iter_messages(topics=wanted, log_time_order=True):
                yield _Raw(channel.topic, self.types[schema.id] if schema else "", message.log_time, message.data)
        except (McapError, OSError, struct.error, ValueError) as err:
            raise ConvertError(_reader_message(self.path, err)) from err

    def close(self) -> None:
        """Close the file."""
        self.stream.close()


def _fields(block: bytes) -> dict[str, bytes]:
    """A bag record header: repeated (uint32 length, b"name=value")."""
    out, pos = {}, 0
    while pos + 4 <= len(block):
        (n,) = struct.unpack_from("<I", block, pos)
        name, _, value = block[pos + 4 : pos + 4 + n].partition(b"=")
        out[name.decode(errors="replace")] = value
        pos += 4 + n
    return out


class _ScanSource(_Source):
    """The tolerant sequential scan of a ROS bag 2.0 file: records in file order up to the first damaged one.

    Connection records inside chunks (as `rosbag record` writes them) give the types. The file is only read.
    """

    ros = RosVersion.ROS1

    def __init__(self, path: Path) -> None:
        self.path, self.warnings = path, []
        self.stream: IO[bytes] = path.open("rb")
        if self.stream.read(13) != _MAGIC:
            self.stream.close()
            msg = f"{path}: not a ROS bag 2.0 file (bad magic line)"
            raise ConvertError(msg)
        self.connections: dict[int, tuple[str, str]] = {}
        self.definitions: dict[str, str] = {}
        # A first pass reads only record headers and connection records, so topics and types are known.
        self.topics = {}
        for _ in self._records(count_only=True):
            pass
        self.store = typestore_from_definitions(self.definitions)
        count = sum(t.count for t in self.topics.values())
        self.warnings.insert(0, f"{path.name}: not readable through its index; the tolerant scan read {count} messages")

    def _read_record(self) -> tuple[dict[str, bytes], bytes] | None:
        head = self.stream.read(4)
        if len(head) < 4:
            return None
        (hlen,) = struct.unpack("<I", head)
        header = self.stream.read(hlen)
        size = self.stream.read(4)
        if len(header) < hlen or len(size) < 4:
            return None
        (dlen,) = struct.unpack("<I", size)
        data = self.stream.read(dlen)
        if len(data) < dlen:
            return None
        return _fields(header), data

    def _connection(self, fields: dict[str, bytes], data: bytes) -> None:
        conn = struct.unpack("<I", fields["conn"])[0]
        meta = _fields(data)
        msgtype = normalize_msgtype(meta["type"].decode())
        topic = fields["topic"].decode()
        self.connections[conn] = (topic, msgtype)
        self.definitions.setdefault(msgtype, meta.get("message_definition", b"").decode())
        self.topics.setdefault(topic, TopicInfo(topic, msgtype, 0, RosVersion.ROS1))

    def _inner(self, blob: bytes, topics: set[str] | None) -> Iterator[tuple[str, str, int, bytes]]:
        pos = 0
        while pos + 4 <= len(blob):
            (hlen,) = struct.unpack_from("<I", blob, pos)
            fields = _fields(blob[pos + 4 : pos + 4 + hlen])
            pos += 4 + hlen
            if pos + 4 > len(blob):
                return
            (dlen,) = struct.unpack_from("<I", blob, pos)
            data = blob[pos + 4 : pos + 4 + dlen]
            pos += 4 + dlen
            op = fields.get("op", b"\0")[0]
            if op == _OP_CONN:
                self._connection(fields, data)
            elif op == _OP_MSG:
                conn = struct.unpack("<I", fields["conn"])[0]
                topic, msgtype = self.connections.get(conn, ("", ""))
                if topics is None:
                    if topic:
                        self.topics[topic].count += 1
                elif topic in topics:
                    sec, nsec = struct.unpack("<II", fields["time"])
                    yield topic, msgtype, sec * 1_000_000_000 + nsec, data

    def _records(self, *, count_only: bool, topics: set[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        self.stream.seek(13)
        while True:
            start = self.stream.tell()
            record = self._read_record()
            if record is None:
                if count_only:
                    end = self.stream.seek(0, 2)
                    if start < end:
                        self.warnings.append(
                            f"{self.path}: tolerant scan stopped at a damaged record at byte "
                            f"{start} of {end}; what follows is lost"
                        )
                return
            fields, data = record
            op = fields.get("op", b"\0")[0]
            if op == _OP_CHUNK:
                try:
                    blob = _decompress(fields.get("compression", b"none").decode(), data)
                except (OSError, ValueError, RuntimeError) as err:
                    if count_only:
                        self.warnings.append(
                            f"{self.path}: tolerant scan stopped at a chunk that does not "
                            f"decompress at byte {start} ({err})"
                        )
                    return
                yield from self._inner(blob, None if count_only else topics)
            elif op == _OP_CONN:
                self._connection(fields, data)
            elif op == _OP_MSG and not count_only and topics is not None:  # messages outside chunks
                conn = struct.unpack("<I", fields["conn"])[0]
                topic, msgtype = self.connections.get(conn, ("", ""))
                if topic in topics:
                    sec, nsec = struct.unpack("<II", fields["time"])
                    yield topic, msgtype, sec * 1_000_000_000 + nsec, data

    def messages(self, topics: set[str], lazy: set[str]) -> Iterator[_Raw]:
        """Messages of the chosen topics in file order (receive order within chunks; `lazy` is not used)."""
        for topic, msgtype, t, data in self._records(count_only=False, topics=topics):
            yield _Raw(topic, msgtype, t, data)

    def close(self) -> None:
        """Close the file."""
        self.stream.close()


def _decompress(kind: str, data: bytes) -> bytes:
    if kind == "none":
        return data
    if kind == "bz2":
        return bz2.decompress(data)
    if kind == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    msg = f"unknown chunk compression {kind!r}"
    raise ValueError(msg)


@dataclass
class Recording:
    """The files of one recording (all ROS1 bags of a split recording, or one rosbag2 folder or MCAP file).

    Attributes:
        files: the inputs, in the order given.
        kind: their container format.
        topics: topic -> type, total count and serialisation.
        warnings: what the tolerant scan skipped.
        late: messages whose header stamp fell behind the reorder window (emitted out of order).
    """

    files: list[Path]
    tolerant: bool = False
    kind: BagKind = BagKind.ROS1
    topics: dict[str, TopicInfo] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    late: int = 0
    _sources: list[_Source] = field(default_factory=list, repr=False)
    _header_types: dict[tuple[int, str], str] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if not self.files:
            msg = "no recording files given; pass the bag(s), rosbag2 folder or MCAP file of one recording"
            raise ConvertError(msg)
        kinds = {classify(p) for p in self.files}
        if len(kinds) > 1:
            names = ", ".join(p.name for p in self.files)
            msg = f"{names}: one recording is ROS1 bags, or one rosbag2 folder, or one MCAP file, not a mix"
            raise ConvertError(msg)
        self.kind = kinds.pop()
        try:
            for path in self.files:
                self._sources.append(self._open(path))
        except BaseException:
            self.close()
            raise
        for source in self._sources:
            self.warnings.extend(source.warnings)
            for name, info in source.topics.items():
                have = self.topics.get(name)
                if have is None:
                    self.topics[name] = TopicInfo(name, info.msgtype, info.count, info.ros)
                else:
                    have.count += info.count

    def _open(self, path: Path) -> _Source:
        if self.kind is BagKind.MCAP:
            return _McapSource(path)
        if self.kind is BagKind.ROS1 and self.tolerant:
            try:
                return _AnySource(path, self.kind)
            except ConvertError:
                return _ScanSource(path)
        return _AnySource(path, self.kind)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close every file."""
        for source in self._sources:
            source.close()
        self._sources.clear()

    @property
    def ros(self) -> RosVersion:
        """ROS 1 or ROS 2 serialisation."""
        return self._sources[0].ros

    def deserialize(self, message: Message) -> Any:
        """Decode a message with the definitions of the file it came from.

        Raises:
            ConvertError: the bytes do not decode.
        """
        return self._sources[message.source].deserialize(self.payload(message), message.msgtype)

    def payload(self, message: Message) -> bytes:
        """All serialised bytes of a message (read now for a lazily read one; safe from several threads).

        Raises:
            ConvertError: the file ends before the message does.
        """
        if message.offset < 0:
            return message.data
        return self._sources[message.source].payload(message.offset, message.size)

    def _leading_header(self, source: int, msgtype: str) -> str:
        """'header' if the type starts with a std_msgs/Header, 'tf' for TFMessage, '' otherwise (cached)."""
        key = (source, msgtype)
        if key not in self._header_types:
            fields = self._sources[source].store.fielddefs.get(msgtype, ([], []))[1]
            first = fields[0][1] if fields else None
            kind = "header" if first is not None and first[1] == _HEADER_TYPE else ""
            self._header_types[key] = "tf" if msgtype == TFMESSAGE else kind
        return self._header_types[key]

    def _stamp(self, source: int, msgtype: str, data: bytes, bag_ns: int) -> tuple[int, int]:
        """(header stamp ns, seq) read straight from the serialised bytes (seq -1 for ROS 2)."""
        kind = self._leading_header(source, msgtype)
        ros1 = self._sources[source].ros is RosVersion.ROS1
        if kind == "header":
            if ros1:
                seq, sec, nsec = struct.unpack_from("<III", data, 0)
                return sec * 1_000_000_000 + nsec, seq
            sec, nsec = struct.unpack_from("<iI", data, 4)  # after the 4-byte CDR encapsulation header
            return sec * 1_000_000_000 + nsec, -1
        if kind == "tf" and len(data) >= 16:
            if ros1:  # uint32 count, then the first TransformStamped's header (seq, sec, nsec)
                count, _, sec, nsec = struct.unpack_from("<IIII", data, 0)
            else:
                count, sec, nsec = struct.unpack_from("<IiI", data, 4)
            if count:
                return sec * 1_000_000_000 + nsec, -1
        return bag_ns, -1

    def messages(self, topics: Iterable[str], *, lazy: Iterable[str] = ()) -> Iterator[Message]:
        """Messages of the topics in receive order, merged across files.

        Args:
            topics: the topics to read.
            lazy: topics whose messages may come without their bytes (large images of which only some are
                needed): `Recording.payload` or `deserialize` reads them.
        """
        wanted, later = set(topics), set(lazy)
        streams = [((raw, i) for raw in source.messages(wanted, later)) for i, source in enumerate(self._sources)]
        for raw, i in heapq.merge(*streams, key=lambda m: m[0].bag_ns):
            stamp, seq = self._stamp(i, raw.msgtype, raw.data, raw.bag_ns)
            yield Message(raw.topic, raw.msgtype, raw.bag_ns, stamp, seq, raw.data, i, raw.offset, raw.size)

    def stamped(
        self, topics: Iterable[str], *, lazy: Iterable[str] = (), window_s: float = REORDER_WINDOW_S
    ) -> Iterator[Message]:
        """Messages of the topics in header-stamp order (`lazy` as in `messages`).

        A message is held until the receive time passes its stamp by `window_s`; one whose stamp is older than
        what was already emitted is emitted at once and counted in `late`.
        """
        window = int(window_s * 1e9)
        heap: list[tuple[int, int, Message]] = []
        counter = itertools.count()
        last = -(2**63)
        for m in self.messages(topics, lazy=lazy):
            if m.stamp_ns < last:
                self.late += 1
                yield m
                continue
            heapq.heappush(heap, (m.stamp_ns, next(counter), m))
            while heap and heap[0][0] <= m.bag_ns - window:
                last = heap[0][0]
                yield heapq.heappop(heap)[2]
        while heap:
            yield heapq.heappop(heap)[2]

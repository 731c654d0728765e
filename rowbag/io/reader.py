"""One reader interface for every field-log format, chosen by content.

``open_bag(path)`` recognises, by magic bytes (not extension):

- MCAP files (``\\x89MCAP0\\r\\n``) with ROS 2 CDR (``cdr``) or ROS 1 (``ros1``) messages;
- ROS 2 bag directories (``metadata.yaml`` with sqlite3 ``.db3`` or ``.mcap`` storage, split bags
  included; a ``.db3`` file or ``metadata.yaml`` given directly opens its directory);
- ROS 1 bags (``#ROSBAG V2.0``).

``Bag.messages()`` streams lazily in log-time order (memory does not grow with bag length) and
decodes with a per-bag rosbags typestore built from the bag's embedded schemas (standard ROS
definitions when a bag carries none), so every message object has ROS field names as attributes.
A message that fails to decode is skipped, counted in ``Bag.warnings`` and warned about once per
topic. Types with no usable definition are *unknown*: listed, never decoded.

A truncated MCAP (no summary/footer, e.g. a recorder killed mid-write) is read by a linear scan
of the records that are intact, in file order (log-time order within each chunk), with a warning.
In an indexed MCAP every chunk read is CRC-checked: a damaged chunk is skipped with a counted
warning and reading goes on with the next. (zstd and lz4 chunks carry no checksum of their own:
without the CRC, a flipped byte decompresses silently into wrong point coordinates.) Chunks are
read with one file read and one decompression each, and messages are views into the
decompressed records (no per-message copy). ``McapBag.chunk_plan`` / ``chunk_messages`` and
``merge_chunks`` expose the indexed reading order, so that other processes can read chunks
ahead (rowbag.replay_prefetch) and yield exactly what ``messages()`` yields.
"""

from __future__ import annotations

import heapq
import os
import struct
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import lz4.frame
import yaml
import zstandard

try:  # ISA-L's CRC-32: the same checksum as zlib's, ~10x faster (1.4 -> 0.1 ms per 4 MB chunk)
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - isal is a dependency; zlib is the fallback
    from zlib import crc32
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2

from rowbag.errors import InputError
from rowbag.io.typestore import BagTypes, ros1_store, ros2_store
from rowbag.io.warn import WarningCounter

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG1_MAGIC = b"#ROSBAG V2.0"
SQLITE_MAGIC = b"SQLite format 3\x00"
FORMATS = ("mcap-ros2", "mcap-ros1", "rosbag2-db3", "rosbag2-mcap", "rosbag1")


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str  # ROS 2 style, e.g. 'sensor_msgs/msg/PointCloud2'
    count: int
    rate_hz: float  # (count - 1) / bag duration: the rate of a topic spanning the bag (0 when undefined)
    known: bool = True  # the type has a definition rowbag can decode


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    log_time: float  # seconds (epoch)
    msg: Any  # decoded rosbags message object (raw bytes when messages(decode=False))


def ros2_msgtype(name: str) -> str:
    """'sensor_msgs/PointCloud2' → 'sensor_msgs/msg/PointCloud2' (ROS 2 names pass through)."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def topic_list(topics: dict[str, TopicInfo]) -> str:
    """'/a (pkg/msg/A), /b (pkg/msg/B)' for error messages."""
    return ", ".join(f"{t.name} ({t.msgtype})" for t in sorted(topics.values(), key=lambda t: t.name)) or "no topics"


class Bag(ABC):
    """A recording opened by ``open_bag``; use as a context manager.

    ``path``, ``format`` (one of FORMATS), ``topics`` (name → TopicInfo, sorted by name),
    ``start_time`` / ``end_time`` (epoch s of the first / last message), ``duration`` (s),
    ``warnings`` (WarningCounter of decode failures, truncation, ...), ``truncated``.
    """

    def __init__(self, path: Path, fmt: str) -> None:
        self.path = path
        self.format = fmt
        self.warnings = WarningCounter()
        self.truncated = False  # MCAP without summary/footer, read by a linear scan
        self._types: dict[str, BagTypes] = {}  # by message encoding
        self._topic_encoding: dict[str, str] = {}  # topic → 'cdr' | 'ros1' | other
        self._start_ns = 0
        self._end_ns = 0
        self.topics: dict[str, TopicInfo] = {}

    # --------------------------------------------------------------------------- bookkeeping

    @property
    def start_time(self) -> float:
        return self._start_ns / 1e9

    @property
    def end_time(self) -> float:
        return self._end_ns / 1e9

    @property
    def duration(self) -> float:
        return max(self._end_ns - self._start_ns, 0) / 1e9

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def _register(self, topic: str, msgtype: str, encoding: str, schema_encoding: str, schema_text: str) -> bool:
        """Make ``topic``'s type decodable; returns whether it is known."""
        if encoding not in ("cdr", "ros1"):
            return False
        if encoding not in self._types:
            self._types[encoding] = BagTypes(ros2_store() if encoding == "cdr" else ros1_store())
        self._topic_encoding[topic] = encoding
        return self._types[encoding].add(msgtype, schema_encoding, schema_text)

    def _set_topics(self, counts: dict[str, tuple[str, int, bool]]) -> None:
        dur = self.duration
        self.topics = {
            name: TopicInfo(name, msgtype, count, (count - 1) / dur if dur > 0 and count > 1 else 0.0, known)
            for name, (msgtype, count, known) in sorted(counts.items())
        }

    def _unknown_reason(self, topic: str) -> str:
        types = self._types.get(self._topic_encoding.get(topic, ""))
        if types is None:
            return "message encoding is neither ROS 2 CDR nor ROS 1"
        return types.errors.get(self.topics[topic].msgtype, "no definition")

    def _check_not_empty(self) -> None:
        if self.message_count == 0:
            self.close()
            raise InputError(f"{self.path} contains no messages ({topic_list(self.topics)})")

    def decode(self, topic: str, msgtype: str, data: bytes | memoryview) -> Any:
        """Deserialise one message of ``topic``; raises on failure."""
        store = self._types[self._topic_encoding[topic]].store
        if self._topic_encoding[topic] == "cdr":
            return store.deserialize_cdr(data, msgtype)
        return store.deserialize_ros1(data, msgtype)

    # ----------------------------------------------------------------------------- messages

    def _time_range(self, start: float | None, end: float | None) -> tuple[int | None, int | None]:
        if start is not None and end is not None and end < start:
            raise InputError(f"--end ({end:g} s) is before --start ({start:g} s)")
        for name, v in (("start", start), ("end", end)):
            if v is not None and v < 0:
                raise InputError(f"--{name} must be >= 0 s from the bag start, got {v:g}")
        s = None if start is None else self._start_ns + int(round(start * 1e9))
        e = None if end is None else self._start_ns + int(round(end * 1e9))
        return s, e

    def _select(self, topics: Iterable[str] | None) -> list[str]:
        if topics is None:
            return [t for t, info in self.topics.items() if info.known]
        chosen = sorted(set(topics))
        missing = [t for t in chosen if t not in self.topics]
        if missing:
            raise InputError(f"bag has no topic {', '.join(missing)}; it has: {topic_list(self.topics)}")
        return chosen

    def messages(self, topics: Iterable[str] | None = None, start: float | None = None, end: float | None = None,
                 decode: bool = True) -> Iterator[BagMessage]:
        """Messages of ``topics`` (default: every topic of known type) in log-time order.

        ``start``/``end``: seconds from the bag start, half-open [start, end).
        ``decode=False`` yields the serialised bytes as ``msg``.
        """
        chosen = self._select(topics)
        s, e = self._time_range(start, end)
        seen = dict.fromkeys(chosen, 0)
        for topic, log_ns, data in self._raw(chosen, s, e):
            seen[topic] += 1
            info = self.topics[topic]
            if not decode:
                yield BagMessage(topic, info.msgtype, log_ns / 1e9, bytes(data))
                continue
            msg = self.decode_or_warn(topic, data, self.warnings.warn)
            if msg is not None:
                yield BagMessage(topic, info.msgtype, log_ns / 1e9, msg)
        if start is None and end is None:
            self.check_counts(seen)

    def decode_or_warn(self, topic: str, data: bytes | memoryview, warn: Callable[[str, str], None]) -> Any:
        """The decoded message, or None after a counted ``warn(key, message)`` (unknown type,
        undecodable bytes): the per-message rule of ``messages()``."""
        info = self.topics[topic]
        if not info.known:
            warn(f"unknown:{topic}", f"cannot decode {topic} ({info.msgtype}): {self._unknown_reason(topic)}; skipped")
            return None
        try:
            return self.decode(topic, info.msgtype, data)
        except Exception as exc:  # noqa: BLE001 - a corrupt message is skipped and counted
            warn(f"decode:{topic}", f"{topic}: a {info.msgtype} message failed to decode "
                 f"({type(exc).__name__}: {exc}); skipping undecodable messages")
            return None

    def check_counts(self, seen: dict[str, int]) -> None:
        """Warn about topics that yielded fewer messages than the index lists (damaged storage)."""
        for topic, n in seen.items():
            if n < self.topics[topic].count:
                self.warnings.warn(f"missing:{topic}", f"{topic}: only {n} of the {self.topics[topic].count} indexed "
                                   "messages could be read (damaged data)")

    def _guarded(self, records: Iterator[tuple[str, int, bytes]]) -> Iterator[tuple[str, int, bytes]]:
        """Pass records through; a storage error (corrupt chunk / row) ends the stream with a warning."""
        try:
            yield from records
        except Exception as exc:  # noqa: BLE001 - damaged storage: keep what was read
            self.warnings.warn("corrupt", f"{self.path}: stopped reading at damaged data "
                               f"({type(exc).__name__}: {exc})".splitlines()[0])

    @abstractmethod
    def _raw(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, bytes | memoryview]]:
        """(topic, log_time_ns, serialised bytes or a view of them) of ``topics`` in [start_ns, end_ns), log-time order."""

    def close(self) -> None:
        """Release the file handles."""

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


# ---------------------------------------------------------------------------------------- MCAP


@dataclass(frozen=True)
class ChunkPlan:
    """Which MCAP chunks and messages one ``messages()`` call reads (picklable)."""

    ids: frozenset[int]  # channel ids of the chosen topics
    start_ns: int | None  # [start_ns, end_ns) log-time window
    end_ns: int | None
    chunks: tuple[ChunkIndex, ...]  # sorted by (message start time, file offset): the reading order


_RECORD = struct.Struct("<BQ")  # opcode, content length
_CHUNK = struct.Struct("<QQQII")  # start time, end time, uncompressed size, uncompressed CRC, compression length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_OP_CHUNK, _OP_MESSAGE = 0x06, 0x05


class DamagedChunkError(ValueError):
    """A chunk record that is truncated, fails its CRC or does not decompress."""


def read_chunk_records(f: Any, index: ChunkIndex) -> memoryview:
    """The decompressed, CRC-checked record area of one chunk: one read and one decompression
    (into a fresh buffer: message views into it stay valid), no per-record copies."""
    f.seek(index.chunk_start_offset)
    raw = memoryview(f.read(index.chunk_length))
    if len(raw) < _RECORD.size + _CHUNK.size:
        raise DamagedChunkError("chunk record truncated")
    opcode, _length = _RECORD.unpack_from(raw, 0)
    if opcode != _OP_CHUNK:
        raise DamagedChunkError(f"no chunk record at byte {index.chunk_start_offset} (opcode {opcode:#x})")
    _t0, _t1, size, crc, n = _CHUNK.unpack_from(raw, _RECORD.size)
    pos = _RECORD.size + _CHUNK.size
    compression = bytes(raw[pos:pos + n]).decode("utf-8", "replace")
    (n_data,) = struct.unpack_from("<Q", raw, pos + n)
    pos += n + 8
    data = raw[pos:pos + n_data]
    if len(data) != n_data:
        raise DamagedChunkError("chunk data truncated")
    if compression == "zstd":
        out: Any = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    elif compression == "lz4":
        out = lz4.frame.decompress(data)
    elif compression == "":
        out = data
    else:
        raise DamagedChunkError(f"unsupported chunk compression {compression!r}")
    if len(out) != size:
        raise DamagedChunkError(f"chunk decompressed to {len(out)} bytes, its header says {size}")
    if crc != 0 and (actual := crc32(out)) != crc:  # zstd / lz4 frames as written carry no checksum of their own
        raise DamagedChunkError(f"crc validation failed in Chunk, expected: {crc}, calculated: {actual}")
    return memoryview(out)


def chunk_message_records(records: memoryview) -> list[tuple[int, int, memoryview]]:
    """(channel id, log time ns, message bytes as a view) of the Message records, in file order."""
    out, pos, end = [], 0, len(records)
    while pos < end:
        if pos + _RECORD.size > end:
            raise DamagedChunkError("record header overruns the chunk")
        opcode, length = _RECORD.unpack_from(records, pos)
        pos += _RECORD.size
        if pos + length > end:
            raise DamagedChunkError("record overruns the chunk")
        if opcode == _OP_MESSAGE:
            if length < _MESSAGE.size:
                raise DamagedChunkError("message record too short")
            channel, _seq, log_time, _pub = _MESSAGE.unpack_from(records, pos)
            out.append((channel, log_time, records[pos + _MESSAGE.size:pos + length]))
        pos += length
    return out


def merge_chunks(chunks: Iterable[ChunkIndex], load: Callable[[ChunkIndex], list[tuple[int, Any]]]) -> Iterator[Any]:
    """Items of all chunks in log-time order (ties: file order), by a heap merge that holds at
    most the chunks overlapping in time. ``load(chunk)`` gives the chunk's (log time, item) in
    file order; it is called in the order of ``ChunkPlan.chunks`` (so it may be prefetched)."""
    heap: list[tuple[int, int, int, Any]] = [(ci.message_start_time, ci.chunk_start_offset, -1, ci) for ci in chunks]
    heapq.heapify(heap)
    while heap:
        _t, offset, i, item = heapq.heappop(heap)
        if i >= 0:
            yield item
            continue
        for j, (log_time, value) in enumerate(load(item)):
            heapq.heappush(heap, (log_time, offset, j, value))


class McapBag(Bag):
    """An MCAP file; indexed reading through the summary, linear scan when it is missing."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, "mcap-ros2")
        self._file = open(path, "rb")  # noqa: SIM115 - closed in close()
        try:
            self._reader = SeekingReader(self._file, record_size_limit=max(path.stat().st_size, 1024))  # summary only
            summary = self._summary()
            # Without chunk indexes the mcap library would sort the whole file in memory: scan instead.
            self._linear = summary is None or summary.statistics is None or not summary.chunk_indexes
            self._chunk_indexes: list[ChunkIndex] = [] if self._linear else list(summary.chunk_indexes)
            if summary is None or summary.statistics is None:
                self._scan_index()
            else:
                self._index_from_summary(summary)
        except InputError:
            self.close()
            raise
        except Exception as exc:  # noqa: BLE001 - any parse failure of the header is bad input
            self.close()
            raise InputError(f"{path} is not a readable MCAP file: {type(exc).__name__}: {exc}".splitlines()[0]) from exc
        if self.truncated and self.message_count == 0:
            self.close()
            raise InputError(f"{path} is truncated (no summary/footer) and holds no recoverable message")
        if self.truncated:
            self.warnings.warn("truncated", f"{path} is truncated (no summary/footer): read {self.message_count} "
                               "recoverable messages by a linear scan")
        self._check_not_empty()

    def _summary(self) -> Any:
        try:
            return self._reader.get_summary()
        except Exception:  # noqa: BLE001 - footer missing or corrupt: truncated file
            self.truncated = True
            return None

    def _add_channel(self, channel: Any, schema: Any) -> tuple[str, bool]:
        name = ros2_msgtype(schema.name) if schema is not None else "unknown"
        enc = schema.encoding if schema is not None else ""
        text = schema.data.decode("utf-8", "replace") if schema is not None else ""
        known = schema is not None and self._register(channel.topic, name, channel.message_encoding, enc, text)
        return name, known

    def _finish_index(self, channels: dict[int, Any], schemas: dict[int, Any], counts: dict[int, int]) -> None:
        by_topic: dict[str, tuple[str, int, bool]] = {}
        encodings = set()
        for cid in sorted(channels):
            ch = channels[cid]
            name, known = self._add_channel(ch, schemas.get(ch.schema_id))
            encodings.add(ch.message_encoding)
            prev = by_topic.get(ch.topic)
            by_topic[ch.topic] = (name, counts.get(cid, 0) + (prev[1] if prev else 0), known if prev is None else prev[2])
        self.format = "mcap-ros1" if encodings and encodings <= {"ros1"} else "mcap-ros2"
        self._set_topics(by_topic)

    def _index_from_summary(self, summary: Any) -> None:
        st = summary.statistics
        self._start_ns, self._end_ns = st.message_start_time, st.message_end_time
        self._channels = dict(summary.channels)
        self._finish_index(summary.channels, summary.schemas, dict(st.channel_message_counts))

    def _scan_index(self) -> None:
        """One linear pass collecting channels, counts and the time range (bounded memory)."""
        channels: dict[int, Any] = {}
        schemas: dict[int, Any] = {}
        counts: dict[int, int] = {}
        t0, t1 = None, None
        for rec in self._linear_records():
            if isinstance(rec, Message):
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                t0 = rec.log_time if t0 is None else min(t0, rec.log_time)
                t1 = rec.log_time if t1 is None else max(t1, rec.log_time)
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
        self._start_ns, self._end_ns = t0 or 0, t1 or 0
        self._channels = channels
        self._finish_index(channels, schemas, counts)

    def _linear_records(self) -> Iterator[Any]:
        """Intact records in file order; chunk contents sorted by log time; stops at damage."""
        self._file.seek(0)
        reader = StreamReader(self._file, emit_chunks=True, record_size_limit=max(self.path.stat().st_size, 1024))
        it = reader.records
        while True:
            try:
                rec = next(it)
            except StopIteration:
                return
            except Exception:  # noqa: BLE001 - truncated or corrupt tail: stop here
                self.truncated = True
                return
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec)
                except Exception:  # noqa: BLE001 - a damaged chunk is skipped
                    self.truncated = True
                    continue
                msgs = sorted((r for r in inner if isinstance(r, Message)), key=lambda m: m.log_time)
                yield from (r for r in inner if not isinstance(r, Message))
                yield from msgs
            else:
                yield rec

    def _raw(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, bytes | memoryview]]:
        if not self._linear:
            plan = self._plan(topics, start_ns, end_ns)
            yield from merge_chunks(plan.chunks, lambda ci: self.chunk_messages(ci, plan, self.warnings.warn))
            return
        wanted = set(topics)
        for rec in self._linear_records():
            if not isinstance(rec, Message) or rec.channel_id not in self._channels:
                continue
            topic = self._channels[rec.channel_id].topic
            if topic in wanted and (start_ns is None or rec.log_time >= start_ns) and (end_ns is None or rec.log_time < end_ns):
                yield topic, rec.log_time, rec.data

    @property
    def indexed(self) -> bool:
        """Chunk indexes are available (False: truncated / unindexed file, read by a linear scan)."""
        return not self._linear

    def chunk_plan(self, topics: Iterable[str] | None = None, start: float | None = None,
                   end: float | None = None) -> ChunkPlan:
        """The chunks ``messages(topics, start, end)`` reads, in the order it reads them (indexed files)."""
        if self._linear:
            raise ValueError(f"{self.path} has no chunk index")
        s, e = self._time_range(start, end)
        return self._plan(self._select(topics), s, e)

    def _plan(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> ChunkPlan:
        ids = frozenset(cid for cid, ch in self._channels.items() if ch.topic in topics)
        chunks = sorted(
            (ci for ci in self._chunk_indexes
             if not ((start_ns is not None and ci.message_end_time < start_ns) or (end_ns is not None and ci.message_start_time >= end_ns))
             and not (ci.message_index_offsets and ids.isdisjoint(ci.message_index_offsets))),
            key=lambda ci: (ci.message_start_time, ci.chunk_start_offset))
        return ChunkPlan(ids, start_ns, end_ns, tuple(chunks))

    def chunk_messages(self, index: ChunkIndex, plan: ChunkPlan,
                       warn: Callable[[str, str], None]) -> list[tuple[int, tuple[str, int, memoryview]]]:
        """(log time, (topic, log time, bytes)) of the planned messages of one chunk, in file
        order; [] after a counted ``warn`` when the chunk is damaged. The bytes are views into
        the chunk's decompressed records (no copy per message)."""
        ids, s, e = plan.ids, plan.start_ns, plan.end_ns
        try:
            records = chunk_message_records(read_chunk_records(self._file, index))
            return [(t, (self._channels[cid].topic, t, data)) for cid, t, data in records
                    if cid in ids and (s is None or t >= s) and (e is None or t < e)]
        except Exception as exc:  # noqa: BLE001 - CRC mismatch, decompression or parse failure
            warn("corrupt", f"{self.path}: skipped a damaged chunk at byte {index.chunk_start_offset} "
                 f"({type(exc).__name__}: {exc})".splitlines()[0])
            return []

    def close(self) -> None:
        self._file.close()


# ------------------------------------------------------------------------------ ROS 1 / ROS 2 bags


class RosbagsBag(Bag):
    """A ROS 1 ``.bag`` file or a ROS 2 bag directory, read with rosbags' readers."""

    def __init__(self, path: Path, fmt: str) -> None:
        super().__init__(path, fmt)
        try:
            self._reader: Any = Reader1(path) if fmt == "rosbag1" else Reader2(path)
            self._reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags' errors are all bad input here
            raise InputError(f"{path} is not a readable {fmt} bag: {type(exc).__name__}: {exc}".splitlines()[0]) from exc
        self._index()
        self._check_not_empty()

    def _index(self) -> None:
        encoding = "ros1" if self.format == "rosbag1" else "cdr"
        by_topic: dict[str, tuple[str, int, bool]] = {}
        self._connections: dict[str, list[Any]] = {}
        for conn in self._reader.connections:
            fmt = conn.msgdef.format
            schema_enc = {MessageDefinitionFormat.MSG: "ros2msg", MessageDefinitionFormat.IDL: "ros2idl"}.get(fmt, "")
            text = conn.msgdef.data if fmt != MessageDefinitionFormat.NONE else ""
            known = self._register(conn.topic, conn.msgtype, encoding, schema_enc, text)
            prev = by_topic.get(conn.topic)
            by_topic[conn.topic] = (conn.msgtype, conn.msgcount + (prev[1] if prev else 0), known if prev is None else prev[2])
            self._connections.setdefault(conn.topic, []).append(conn)
        if self._reader.message_count:
            self._start_ns = self._reader.start_time
            self._end_ns = max(self._reader.end_time - 1, self._start_ns)  # rosbags: end = last + 1 ns
        self._set_topics(by_topic)

    def _raw(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, bytes]]:
        conns = [c for t in topics for c in self._connections[t]]
        if not conns:
            return
        it = self._reader.messages(connections=conns, start=start_ns, stop=end_ns)
        yield from self._guarded(((conn.topic, t, data) for conn, t, data in it))

    def close(self) -> None:
        self._reader.close()


# ----------------------------------------------------------------------------------- detection


def _rosbag2_format(directory: Path) -> str:
    try:
        meta = yaml.safe_load((directory / "metadata.yaml").read_text())
        storage = meta["rosbag2_bagfile_information"]["storage_identifier"]
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"{directory / 'metadata.yaml'} is not valid ROS 2 bag metadata: {exc}".splitlines()[0]) from exc
    if storage == "sqlite3":
        return "rosbag2-db3"
    if storage == "mcap":
        return "rosbag2-mcap"
    raise InputError(f"{directory} uses storage {storage!r}; rowbag reads sqlite3 and mcap ROS 2 bags")


def detect_format(path: Path) -> tuple[Path, str]:
    """(path to open, format) from the content at ``path``; InputError when it is not a bag."""
    if not path.exists():
        raise InputError(f"no such file or directory: {path}")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return path, _rosbag2_format(path)
        raise InputError(f"{path} is a directory but not a ROS 2 bag (no metadata.yaml)")
    if path.name == "metadata.yaml":
        return path.parent, _rosbag2_format(path.parent)
    size = path.stat().st_size
    if size == 0:
        raise InputError(f"{path} is empty (0 bytes), not a bag")
    with open(path, "rb") as f:
        head = f.read(16)
    if head.startswith(MCAP_MAGIC):
        return path, "mcap"
    if head.startswith(ROSBAG1_MAGIC):
        return path, "rosbag1"
    if head.startswith(SQLITE_MAGIC):
        if (path.parent / "metadata.yaml").is_file():
            return path.parent, _rosbag2_format(path.parent)
        raise InputError(f"{path} is a ROS 2 sqlite3 storage file without its metadata.yaml; open the bag directory")
    raise InputError(f"{path} is not a bag: unrecognised content (expected MCAP, a ROS 1 .bag or a ROS 2 bag directory)")


def open_bag(path: str | os.PathLike[str]) -> Bag:
    """Open any supported recording (format chosen by content); InputError with a clear message."""
    target, fmt = detect_format(Path(path))
    if fmt == "mcap":
        return McapBag(target)
    return RosbagsBag(target, fmt)

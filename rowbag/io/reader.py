"""One reader interface for every field-log format, chosen by content.

``open_bag(path)`` recognises, by magic bytes (not extension):

- MCAP files (``\\x89MCAP0\\r\\n``) with ROS 2 CDR (``cdr``) or ROS 1 (``ros1``) messages;
- ROS 2 bag directories (``metadata.yaml`` with sqlite3 ``.db3`` or ``.mcap`` storage, split bags
  included; a ``.db3`` file or ``metadata.yaml`` given directly opens its directory);
- ROS 1 bags (``#ROSBAG V2.0``).

Recordings that were not closed (a ROS 1 bag without a readable index, a ROS 2 bag directory
without metadata.yaml, a cut MCAP storage file rosbags refuses) are read by
``rowbag.io.unclosed`` from what they hold.

``Bag.messages()`` streams lazily in log-time order (memory does not grow with bag length) and
decodes with a per-bag rosbags typestore built from the bag's embedded schemas (standard ROS
definitions when a bag carries none), so every message object has ROS field names as attributes.
A message that fails to decode is skipped, counted in ``Bag.warnings`` and warned about once per
topic. Types with no usable definition are *unknown*: listed, never decoded.

An MCAP's summary (channels, statistics, chunk indexes) is a hint: it is checked against the
data section (``McapBag``), every disagreement is a counted warning and the data is used. Chunks
are read through a chunk list built from the data section, so a truncated MCAP (no
summary/footer, e.g. a recorder killed mid-write) is read from its intact chunks like an indexed
one, with a warning; only files with messages outside chunks are read by a linear scan. Every
chunk read is CRC-checked when it has a CRC: a damaged chunk is skipped with a counted warning
and reading goes on with the next. (zstd and lz4 chunks carry no checksum of their own: without
the CRC, a flipped byte decompresses silently into wrong point coordinates.) ``Bag.integrity``
says what is checksummed. Chunks are read with one file read and one decompression each, and
messages are views into the decompressed records (no per-message copy).
``McapBag.chunk_plan`` / ``chunk_messages`` and ``merge_chunks`` expose the reading order, so
that other processes can read chunks ahead (rowbag.replay_prefetch) and yield exactly what
``messages()`` yields.

Every format yields messages with equal log times in topic-name order (each topic's in
recorded order), drops a message recorded twice, and warns when fewer messages are read than
indexed (in a ``start`` / ``end`` window too).
"""

from __future__ import annotations

import heapq
import math
import os
import sqlite3
import struct
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Channel, ChunkIndex, Message, Schema
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2

from rowbag.errors import InputError
from rowbag.io.mcap_records import (
    KNOWN_OPCODES,
    MAGIC,
    MESSAGE,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_SCHEMA,
    RECORD,
    CHUNK,
    ChunkRecords,
    DataChunk,
    DataSection,
    chunk_bytes,
    parse_channel,
    parse_schema,
    read_chunk_records,
    read_cut_chunk,
    read_footer,
    scan_data_section,
    split_chunk,
    summary_crc_ok,
)
from rowbag.io import rosbag1_records
from rowbag.io.typestore import BagTypes, ros1_store, ros2_store
from rowbag.io.warn import WarningCounter

MCAP_MAGIC = MAGIC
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
        for name, v in (("start", start), ("end", end)):
            if v is not None and not math.isfinite(v):
                raise InputError(f"--{name} must be a finite number of seconds, got {v:g}")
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
        for topic, log_ns, data in self._ordered(self._raw(chosen, s, e)):
            seen[topic] += 1
            info = self.topics[topic]
            if not decode:
                yield BagMessage(topic, info.msgtype, log_ns / 1e9, bytes(data))
                continue
            msg = self.decode_or_warn(topic, data, self.warnings.warn)
            if msg is not None:
                yield BagMessage(topic, info.msgtype, log_ns / 1e9, msg)
        self.check_counts(seen, start, end)

    def _ordered(self, raw: Iterator[tuple[str, int, Any]]) -> Iterator[tuple[str, int, Any]]:
        """The tie-break of every format: messages with equal log times come in topic-name order,
        each topic's in recorded order; a message repeated with the same topic, log time and
        bytes (a duplicated record or chunk) is read once; log times running backwards (damaged
        chunk headers) are a counted warning."""
        group: list[tuple[str, int, Any]] = []
        last = None
        for item in raw:
            t = item[1]
            if group and t != group[0][1]:
                yield from self._tie_group(group)
                group = []
            if last is not None and t < last:
                self.warnings.warn("order", f"{self.path}: messages out of log-time order ({t / 1e9:.6f} s after "
                                   f"{last / 1e9:.6f} s); read in the order stored")
            last = t if last is None else max(last, t)
            group.append(item)
        yield from self._tie_group(group)

    def _tie_group(self, group: list[tuple[str, int, Any]]) -> list[tuple[str, int, Any]]:
        if len(group) < 2:
            return group
        group.sort(key=lambda m: m[0])  # stable: recorded order within a topic
        out: list[tuple[str, int, Any]] = []
        seen: dict[tuple[str, int], list[Any]] = {}
        for topic, t, data in group:
            same = seen.setdefault((topic, len(data)), [])
            if any(d == data for d in same):  # bytes compared only for the same topic, time and size
                self.warnings.warn("duplicate:message", f"{self.path}: a message of {topic} is recorded twice "
                                   f"(log time {t / 1e9:.6f} s); read once")
                continue
            same.append(data)
            out.append((topic, t, data))
        return out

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

    def check_counts(self, seen: dict[str, int], start: float | None = None, end: float | None = None) -> None:
        """Warn about topics that yielded fewer messages than the index lists (damaged storage);
        in a time window [start, end) against the index's count within it."""
        s, e = self._time_range(start, end)
        for topic, n in seen.items():
            want = self.topics[topic].count if s is None and e is None else self.expected_count(topic, s, e)
            if n < want:
                where = "" if s is None and e is None else " in the time window"
                self.warnings.warn(f"missing:{topic}", f"{topic}: only {n} of the {want} indexed messages{where} "
                                   "could be read (damaged data)")

    def expected_count(self, topic: str, start_ns: int | None, end_ns: int | None) -> int:
        """Messages of ``topic`` the index lists in [start_ns, end_ns) (the whole count where
        the format keeps no per-message index)."""
        return self.topics[topic].count

    @property
    def integrity(self) -> dict[str, Any]:
        """What in this bag is checksummed: {"checksums": "all" | "partial" | "none", "checked",
        "units", "note"} (``rowbag info``, summary.json)."""
        return {"checksums": "none", "checked": 0, "units": 0,
                "note": f"{self.format} bags carry no checksums: damage inside messages cannot be detected"}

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


def merge_chunks(chunks: Iterable[ChunkIndex], load: Callable[[ChunkIndex], list[tuple[int, Any]]],
                 topic_of: Callable[[Any], str] = lambda item: item[0]) -> Iterator[Any]:
    """Items of all chunks in log-time order, by a heap merge that holds at most the chunks
    overlapping in time. Equal log times: topic name order, then file order (the tie-break of
    ``Bag.messages`` for every format). ``load(chunk)`` gives the chunk's (log time, item) in
    file order; it is called in the order of ``ChunkPlan.chunks`` (so it may be prefetched)."""
    heap: list[tuple[int, str, int, int, Any]] = [(ci.message_start_time, "", ci.chunk_start_offset, -1, ci) for ci in chunks]
    heapq.heapify(heap)
    while heap:
        _t, _topic, offset, i, item = heapq.heappop(heap)
        if i >= 0:
            yield item
            continue
        for j, (log_time, value) in enumerate(load(item)):
            heapq.heappush(heap, (log_time, topic_of(value), offset, j, value))


def _channel_text(ch: Any, schemas: dict[int, Any]) -> str:
    s = schemas.get(ch.schema_id)
    return f"{ch.topic} ({s.name if s is not None else 'no schema'}, {ch.message_encoding})"


class McapBag(Bag):
    """An MCAP file. What the file says of itself (summary: channels, schemas, statistics, chunk
    indexes) is checked against its data section (chunk and message index records, the schema
    and channel records written with the messages); every disagreement is a counted warning and
    the data wins. Chunks are read in log-time order through a chunk list built from the data
    section (so truncated and summary-less files are read like indexed ones); a file whose data
    section holds messages outside chunks is read by a linear scan."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, "mcap-ros2")
        self._file = open(path, "rb")  # noqa: SIM115 - closed in close()
        self._linear = False
        self._data_chunks: dict[int, DataChunk] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._channels: dict[int, Any] = {}
        self._schemas: dict[int, Any] = {}
        self._summary_crc: bool | None = None
        try:
            self._open()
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
            cut = sum(len(t) for c in self._data_chunks.values() if c.cut for t in c.times.values())
            tail = f", {cut} of them from the complete records of the chunk it ends in (not CRC-checked)" if cut else ""
            self.warnings.warn("truncated", f"{path} is truncated (no summary/footer): read {self.message_count} "
                               f"recoverable messages from its intact chunks{tail}")
        self._check_not_empty()

    # ----------------------------------------------------------------------------- opening
    def _open(self) -> None:
        f, size = self._file, self.path.stat().st_size
        footer = read_footer(f, size)
        summary = None
        if footer is None:
            self.truncated = True
        else:
            self._summary_crc = summary_crc_ok(f, footer)
            if self._summary_crc is False:
                self.warnings.warn("summary:crc", f"{self.path}: the summary section fails its CRC; channels, counts "
                                   "and chunks are taken from the data records")
            else:
                summary = self._summary(size)
        # a summary that fails its CRC may have moved (bytes lost or added before it): the data
        # section is then walked up to the footer, and ends at its DataEnd record
        trusted = footer is not None and self._summary_crc is not False
        data_end = (footer.summary_start or footer.offset) if trusted else footer.offset if footer is not None else size
        resume = [ci.chunk_start_offset for ci in summary.chunk_indexes] if summary is not None else []
        data = scan_data_section(f, data_end, resume, truncated=footer is None)
        picked = sum(r is not None for _, r in data.resumed)
        if picked:
            ends = "" if data.complete else "; the data section then ends early"
            self.warnings.warn("data:damaged", f"{self.path}: {len(data.resumed)} damaged record(s) in the data section "
                               f"(the first: {data.reason}, byte {data.stopped_at}); reading picked up again at the next "
                               f"intact chunk record {picked} time(s){ends}")
        elif footer is not None and data.stopped_at is not None:
            what = "damaged records skipped" if data.complete else "the data section ends early"
            self.warnings.warn("data:damaged", f"{self.path}: {what} ({data.reason}, byte {data.stopped_at})")
        if data.loose_messages:
            self._linear = True
            self._scan_index()
            if summary is not None:
                self._compare_summary(summary)
            return
        self._index_from_data(data, summary, data_end)
        if summary is not None:
            self._compare_summary(summary)

    def _summary(self, size: int) -> Any:
        try:
            self._file.seek(0)
            reader = SeekingReader(self._file, record_size_limit=max(size, 1024))
            return reader.get_summary()
        except Exception as exc:  # noqa: BLE001 - a summary that does not parse is no summary
            self.warnings.warn("summary:unreadable", f"{self.path}: the summary section does not parse "
                               f"({type(exc).__name__}); channels, counts and chunks are taken from the data records")
            return None

    def _index_from_data(self, data: DataSection, summary: Any, data_end: int) -> None:
        """The chunk list, channels, schemas, counts and time range, from the data section.

        The message indexes (beside each chunk, no checksum) are used as they are only when they
        agree with the summary (chunk list, per-chunk times and channels, statistics); otherwise,
        and without a summary, every chunk is decompressed (CRC-checked) here and its messages
        are counted: the data decides."""
        if not data.complete and data.chunks:  # the walk stopped after it: its message indexes may be cut short
            data.chunks[-1].indexed = False
        chunks = {c.offset: c for c in data.chunks}
        consistent = summary is not None and summary.statistics is not None
        if summary is not None and summary.chunk_indexes:
            consistent &= self._check_chunk_index(summary.chunk_indexes, chunks, data_end)
        elif summary is not None and data.chunks:
            consistent = False
            self.warnings.warn("index:chunks", f"{self.path}: the summary lists no chunk index; "
                               f"{len(data.chunks)} chunks found in the data section")
        consistent &= self._drop_duplicate_chunks(chunks)
        consistent &= all(c.indexed for c in chunks.values())
        if consistent:
            st = summary.statistics
            counts, t0, t1 = _index_counts(chunks)
            consistent = (counts == {k: v for k, v in st.channel_message_counts.items() if v}
                          and (t0, t1) == (st.message_start_time, st.message_end_time))
        self._schemas, self._channels = dict(data.schemas), dict(data.channels)
        for c in sorted(chunks.values(), key=lambda c: c.offset):
            if not consistent or not c.indexed:  # the messages themselves: membership, counts, times
                if not self._learn_chunk(c) or (c.cut and not any(len(t) for t in c.times.values())):
                    del chunks[c.offset]
            elif set(c.times) - set(self._channels) and not self._learn_chunk(c, records_only=True):
                del chunks[c.offset]  # decompressed only for the schema / channel records written with the data
        known_from_data = set(self._channels)
        if summary is not None:
            for cid, ch in summary.channels.items():
                self._channels.setdefault(cid, ch)
            for sid, s in summary.schemas.items():
                self._schemas.setdefault(sid, s)
        self._data_chunks = chunks
        self._chunk_indexes = [c.index() for c in sorted(chunks.values(), key=lambda c: c.offset)]
        counts, t0, t1 = _index_counts(chunks)
        orphans = sorted(cid for cid in counts if cid not in self._channels)
        if orphans:
            self.warnings.warn("data:channel", f"{self.path}: {sum(counts[c] for c in orphans)} messages of channel(s) "
                               f"{', '.join(map(str, orphans))} have no channel record; skipped")
        self._start_ns, self._end_ns = t0 or 0, t1 or 0
        self._counts = counts
        self._known_from_data = known_from_data
        self._finish_index(self._channels, self._schemas, counts)

    def _check_chunk_index(self, indexes: list[ChunkIndex], chunks: dict[int, DataChunk], data_end: int) -> bool:
        """Warn about chunk index entries that disagree with the data section; True when all agree."""
        offsets = [ci.chunk_start_offset for ci in indexes]
        ok = len(set(offsets)) == len(offsets) and set(offsets) == set(chunks)
        for ci in indexes:
            c = chunks.get(ci.chunk_start_offset)
            if c is not None and ((ci.message_start_time, ci.message_end_time, ci.chunk_length) != (c.start_time, c.end_time, c.length)
                                  or set(ci.message_index_offsets) != set(c.times)):
                ok = False
                self.warnings.warn("index:entry", f"{self.path}: the chunk index entry for byte {c.offset} disagrees "
                                   "with the chunk's own header and message indexes; the chunk's messages are counted")
        if len(set(offsets)) < len(offsets):
            self.warnings.warn("index:duplicate", f"{self.path}: the chunk index lists {len(offsets) - len(set(offsets))} "
                               "chunk(s) twice; each is read once")
        for ci in indexes:
            if ci.chunk_start_offset in chunks:
                continue
            probe = probe_chunk(self._file, ci.chunk_start_offset, self.path.stat().st_size)
            if probe is None:
                self.warnings.warn("index:chunk", f"{self.path}: the chunk index points at byte {ci.chunk_start_offset}, "
                                   "where there is no chunk; ignored")
            else:
                self.warnings.warn("index:extra", f"{self.path}: a chunk at byte {ci.chunk_start_offset} is in the chunk "
                                   "index but outside the data section's records; read and checked")
                chunks[probe.offset] = probe
        missing = sorted(set(chunks) - set(offsets))
        if missing:
            self.warnings.warn("index:missing", f"{self.path}: {len(missing)} chunk(s) of the data section (first at byte "
                               f"{missing[0]}) are missing from the chunk index; read anyway")
        return ok

    def _drop_duplicate_chunks(self, chunks: dict[int, DataChunk]) -> bool:
        """A chunk whose record is byte for byte another's (a copy appended or written twice) is
        read once; True when there is none."""
        n = len(chunks)
        groups: dict[tuple, list[DataChunk]] = {}
        for c in sorted(chunks.values(), key=lambda c: c.offset):
            groups.setdefault((c.start_time, c.end_time, c.uncompressed_size, c.crc, c.compressed_size, c.length), []).append(c)
        for group in groups.values():
            kept: list[tuple[DataChunk, bytes]] = []
            for c in group if len(group) > 1 else ():
                raw = chunk_bytes(self._file, c.offset, c.length)[RECORD.size:]
                twin = next((k for k, kraw in kept if kraw == raw), None)
                if twin is None:
                    kept.append((c, raw))
                    continue
                self.warnings.warn("duplicate:chunk", f"{self.path}: the chunk at byte {c.offset} is a copy of the "
                                   f"chunk at byte {twin.offset}; read once")
                del chunks[c.offset]
        return len(chunks) == n

    def _learn_chunk(self, c: DataChunk, records_only: bool = False) -> bool:
        """Decompress one chunk at opening: its membership and log times (chunks without message
        indexes), or only its schema / channel records. False after a counted warning when damaged."""
        try:
            recs = self._records(c.index(), c)
        except Exception as exc:  # noqa: BLE001 - CRC mismatch, decompression or parse failure
            self._warn_damaged(c.offset, exc, self.warnings.warn)
            return False
        for sid, s in recs.schemas.items():
            self._schemas.setdefault(sid, s)
        for cid, ch in recs.channels.items():
            self._channels.setdefault(cid, ch)
        if not records_only:
            times: dict[int, list[int]] = {}
            for cid, _seq, t, _data in recs.messages:
                times.setdefault(cid, []).append(t)
            actual = {cid: np.asarray(v, np.uint64) for cid, v in times.items()}
            if c.indexed and ({k: len(v) for k, v in c.times.items() if len(v)} != {k: len(v) for k, v in actual.items()}
                              or any(not np.array_equal(np.sort(c.times[k]), np.sort(v)) for k, v in actual.items() if k in c.times)):
                self.warnings.warn("index:messages", f"{self.path}: the message index of the chunk at byte {c.offset} "
                                   "disagrees with its messages; the messages are used")
            c.times, c.indexed, c.learned = actual, True, True
        return True

    def _compare_summary(self, summary: Any) -> None:
        """Warn about every way the summary disagrees with the data (the data is used)."""
        data_ch, data_sc = self._channels, self._schemas
        for cid in sorted(set(data_ch) | set(summary.channels)):
            ours, theirs = data_ch.get(cid), summary.channels.get(cid)
            if theirs is None:
                self.warnings.warn("summary:channels", f"{self.path}: the summary lacks channel {cid} "
                                   f"({_channel_text(ours, data_sc)}); using the data's channel record")
            elif ours is not None and cid in getattr(self, "_known_from_data", set(data_ch)) and \
                    (ours.topic, ours.schema_id, ours.message_encoding) != (theirs.topic, theirs.schema_id, theirs.message_encoding):
                self.warnings.warn("summary:channels", f"{self.path}: channel {cid} is {_channel_text(ours, data_sc)} in "
                                   f"the data but {_channel_text(theirs, summary.schemas)} in the summary; using the data")
        for sid in sorted(set(summary.schemas) & set(data_sc)):
            a, b = data_sc[sid], summary.schemas[sid]
            if (a.name, a.encoding, bytes(a.data)) != (b.name, b.encoding, bytes(b.data)):
                self.warnings.warn("summary:schemas", f"{self.path}: schema {sid} is {a.name} in the data but "
                                   f"{b.name} (or a different definition) in the summary; using the data")
        st = summary.statistics
        if st is None:
            return
        counts = getattr(self, "_counts", None)
        if counts is not None and not self._linear:
            diff = sorted(cid for cid in set(counts) | set(st.channel_message_counts)
                          if counts.get(cid, 0) != st.channel_message_counts.get(cid, 0))
            if diff or st.message_count != sum(counts.values()):
                cid = diff[0] if diff else None
                detail = (f"channel {cid}: {st.channel_message_counts.get(cid, 0)} in the statistics, {counts.get(cid, 0)} "
                          "in the data" if cid is not None else
                          f"{st.message_count} messages in the statistics, {sum(counts.values())} in the data")
                self.warnings.warn("summary:statistics", f"{self.path}: the summary statistics disagree with the data "
                                   f"({detail}); using the data")
        if self.message_count and (st.message_start_time, st.message_end_time) != (self._start_ns, self._end_ns):
            self.warnings.warn("summary:time", f"{self.path}: the summary statistics say the messages span "
                               f"{st.message_start_time / 1e9:.3f}-{st.message_end_time / 1e9:.3f} s, the data "
                               f"{self._start_ns / 1e9:.3f}-{self._end_ns / 1e9:.3f} s; using the data")

    def _add_channel(self, channel: Any, schema: Any) -> tuple[str, bool]:
        name = ros2_msgtype(schema.name) if schema is not None else "unknown"
        enc = schema.encoding if schema is not None else ""
        text = bytes(schema.data).decode("utf-8", "replace") if schema is not None else ""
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

    # ------------------------------------------------------------------------ linear reading
    def _scan_index(self) -> None:
        """One linear pass collecting channels, counts and the time range (bounded memory)."""
        channels: dict[int, Any] = {}
        schemas: dict[int, Any] = {}
        counts: dict[int, int] = {}
        t0, t1 = None, None
        self._linear_chunks = (0, 0)  # chunks, chunks with a CRC
        for rec in self._linear_records(self.warnings.warn, count_chunks=True):
            if isinstance(rec, Message):
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                t0 = rec.log_time if t0 is None else min(t0, rec.log_time)
                t1 = rec.log_time if t1 is None else max(t1, rec.log_time)
            elif isinstance(rec, Channel):
                channels.setdefault(rec.id, rec)
            elif isinstance(rec, Schema):
                schemas.setdefault(rec.id, rec)
        self._start_ns, self._end_ns = t0 or 0, t1 or 0
        self._channels, self._schemas, self._counts = channels, schemas, counts
        self._finish_index(channels, schemas, counts)

    def _linear_records(self, warn: Callable[[str, str], None], count_chunks: bool = False) -> Iterator[Any]:
        """Intact records in file order (chunks CRC-checked, their messages sorted by log time);
        a damaged chunk is skipped with a counted warning, the walk stops at a damaged record."""
        f, size = self._file, self.path.stat().st_size
        pos = len(MAGIC)
        while pos + RECORD.size <= size:
            f.seek(pos)
            op, length = RECORD.unpack(f.read(RECORD.size))
            body = pos + RECORD.size
            if op not in KNOWN_OPCODES or body + length > size or op in (OP_DATA_END, OP_FOOTER):
                return
            f.seek(body)
            raw = memoryview(f.read(length))
            try:
                if op == OP_MESSAGE:
                    cid, seq, t, pub = MESSAGE.unpack_from(raw, 0)
                    yield Message(channel_id=cid, sequence=seq, log_time=t, publish_time=pub, data=raw[MESSAGE.size:])
                elif op == OP_SCHEMA:
                    yield parse_schema(raw)
                elif op == OP_CHANNEL:
                    yield parse_channel(raw)
                elif op == OP_CHUNK:
                    if count_chunks:
                        n, k = self._linear_chunks
                        crc = CHUNK.unpack_from(raw, 0)[3] if len(raw) >= CHUNK.size else 0
                        self._linear_chunks = (n + 1, k + (crc != 0))
                    try:
                        recs = split_chunk(read_chunk_records(f, _At(pos, RECORD.size + length)))
                    except Exception as exc:  # noqa: BLE001 - a damaged chunk is skipped
                        self._warn_damaged(pos, exc, warn)
                    else:
                        yield from recs.schemas.values()
                        yield from recs.channels.values()
                        for cid, seq, t, data in sorted(recs.messages, key=lambda m: m[2]):
                            yield Message(channel_id=cid, sequence=seq, log_time=t, publish_time=t, data=data)
            except (struct.error, ValueError, UnicodeDecodeError):
                warn("data:damaged", f"{self.path}: a damaged record at byte {pos}; skipped")
            pos = body + length

    def _raw(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, bytes | memoryview]]:
        if not self._linear:
            plan = self._plan(topics, start_ns, end_ns)
            yield from merge_chunks(plan.chunks, lambda ci: self.chunk_messages(ci, plan, self.warnings.warn))
            return
        wanted = set(topics)
        for rec in self._linear_records(lambda key, message: None):  # warned when the index was built
            if not isinstance(rec, Message) or rec.channel_id not in self._channels:
                continue
            topic = self._channels[rec.channel_id].topic
            if topic in wanted and (start_ns is None or rec.log_time >= start_ns) and (end_ns is None or rec.log_time < end_ns):
                yield topic, rec.log_time, rec.data

    # ----------------------------------------------------------------------- chunked reading
    @property
    def indexed(self) -> bool:
        """Read chunk by chunk through the chunk list (False: messages outside chunks, linear scan)."""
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
             and not ids.isdisjoint(ci.message_index_offsets)),
            key=lambda ci: (ci.message_start_time, ci.chunk_start_offset))
        return ChunkPlan(ids, start_ns, end_ns, tuple(chunks))

    def expected_count(self, topic: str, start_ns: int | None, end_ns: int | None) -> int:
        """Messages of ``topic`` in [start_ns, end_ns) by the message indexes of the data section."""
        ids = [cid for cid, ch in self._channels.items() if ch.topic == topic]
        n = 0
        for c in self._data_chunks.values():
            for cid in ids:
                t = c.times.get(cid)
                if t is not None:
                    n += int(np.count_nonzero((t >= (start_ns or 0)) & (t < (end_ns if end_ns is not None else 2**64 - 1))))
        return n

    def chunk_messages(self, index: ChunkIndex, plan: ChunkPlan,
                       warn: Callable[[str, str], None]) -> list[tuple[int, tuple[str, int, memoryview]]]:
        """(log time, (topic, log time, bytes)) of the planned messages of one chunk, in file
        order; [] after a counted ``warn`` when the chunk is damaged. The chunk's messages are
        checked against its message index and header (counted warnings), a message repeated in
        it (same channel, sequence, log time and bytes) is read once. The bytes are views into
        the chunk's decompressed records (no copy per message)."""
        ids, s, e = plan.ids, plan.start_ns, plan.end_ns
        try:
            recs = self._records(index)
        except Exception as exc:  # noqa: BLE001 - CRC mismatch, decompression or parse failure
            self._warn_damaged(index.chunk_start_offset, exc, warn)
            return []
        self._verify_chunk(index, recs, warn)
        out, seen = [], {}
        for cid, seq, t, data in recs.messages:
            if cid not in ids or (s is not None and t < s) or (e is not None and t >= e):
                continue
            twin = seen.setdefault((cid, seq, t), data)
            if twin is not data and twin == data:  # bytes compared only for the same channel, sequence and time
                warn("duplicate:message", f"{self.path}: a message of {self._channels[cid].topic} is recorded twice "
                     f"(sequence {seq}, log time {t / 1e9:.6f} s); read once")
                continue
            out.append((t, (self._channels[cid].topic, t, data)))
        return out

    def _records(self, index: ChunkIndex, chunk: DataChunk | None = None) -> ChunkRecords:
        """The records of one chunk (``chunk``: its data-section entry, default the chunk list's):
        CRC-checked, or, of the chunk the end of a truncated file cuts, the complete records of
        what is there (``read_cut_chunk``)."""
        c = chunk if chunk is not None else self._data_chunks.get(index.chunk_start_offset)
        if c is not None and c.cut:
            return split_chunk(read_cut_chunk(self._file, c), partial=True)
        return split_chunk(read_chunk_records(self._file, index))

    def _verify_chunk(self, index: ChunkIndex, recs: ChunkRecords, warn: Callable[[str, str], None]) -> None:
        c = self._data_chunks.get(index.chunk_start_offset)
        counts: dict[int, int] = {}
        for cid, _seq, _t, _data in recs.messages:
            counts[cid] = counts.get(cid, 0) + 1
        if c is not None and not c.learned and c.indexed and counts != {cid: len(t) for cid, t in c.times.items() if len(t)}:
            warn("index:messages", f"{self.path}: the chunk at byte {c.offset} holds other messages than its message "
                 "index lists; its messages are used")
        times = [t for _cid, _seq, t, _data in recs.messages]
        if times and (min(times) < index.message_start_time or max(times) > index.message_end_time):
            warn("index:times", f"{self.path}: the chunk at byte {index.chunk_start_offset} holds messages outside the "
                 "time range its header states; they may come out of log-time order")
        for cid, ch in recs.channels.items():
            ours = self._channels.get(cid)
            if ours is not None and (ch.topic, ch.schema_id, ch.message_encoding) != (ours.topic, ours.schema_id, ours.message_encoding):
                warn("data:channel", f"{self.path}: channel {cid} is redefined as {ch.topic} in the chunk at byte "
                     f"{index.chunk_start_offset}; the first definition is used")

    def _warn_damaged(self, offset: int, exc: BaseException, warn: Callable[[str, str], None]) -> None:
        warn("corrupt", f"{self.path}: skipped a damaged chunk at byte {offset} ({type(exc).__name__}: {exc})".splitlines()[0])

    @property
    def integrity(self) -> dict[str, Any]:
        if self._linear:
            units, checked = self._linear_chunks
            parts = ["messages outside chunks carry no checksum: damage in them cannot be detected"]
            return {"checksums": "partial" if checked else "none", "checked": checked, "units": units, "note": "; ".join(parts)}
        units = len(self._data_chunks)
        checked = sum(1 for c in self._data_chunks.values() if c.crc != 0 and not c.cut)
        cut = sum(1 for c in self._data_chunks.values() if c.cut)
        parts = []
        if checked + cut < units:
            parts.append(f"{units - checked - cut} of {units} chunks have no CRC (written without one): damage in them "
                         "cannot be detected")
        if cut:
            parts.append("the chunk the file ends in is cut: its complete records are read without a CRC check")
        if self._summary_crc is None and not self.truncated:
            parts.append("the summary section has no CRC")
        if not parts:
            parts.append(f"every chunk ({units}) is CRC-checked when read" + ("" if self.truncated else "; the summary CRC matches"))
        level = "all" if checked == units and units else ("none" if checked == 0 else "partial")
        return {"checksums": level, "checked": checked, "units": units, "note": "; ".join(parts)}

    def close(self) -> None:
        self._file.close()


def _index_counts(chunks: dict[int, DataChunk]) -> tuple[dict[int, int], int | None, int | None]:
    """Messages per channel and the first / last log time over ``chunks``' message times."""
    counts: dict[int, int] = {}
    t0, t1 = None, None
    for c in chunks.values():
        for cid, times in c.times.items():
            if len(times):
                counts[cid] = counts.get(cid, 0) + len(times)
                t0 = int(times.min()) if t0 is None else min(t0, int(times.min()))
                t1 = int(times.max()) if t1 is None else max(t1, int(times.max()))
    return counts, t0, t1


@dataclass(frozen=True)
class _At:
    """Where a chunk record is (what read_chunk_records needs of a ChunkIndex)."""

    chunk_start_offset: int
    chunk_length: int


def probe_chunk(f: Any, offset: int, size: int) -> DataChunk | None:
    """The chunk record at ``offset`` (header only, no message index), or None."""
    if offset + RECORD.size + CHUNK.size + 8 > size:
        return None
    f.seek(offset)
    head = f.read(RECORD.size + CHUNK.size)
    op, length = RECORD.unpack_from(head, 0)
    if op != OP_CHUNK or offset + RECORD.size + length > size or length < CHUNK.size + 8:
        return None
    t0, t1, usize, crc, n = CHUNK.unpack_from(head, RECORD.size)
    tail = f.read(n + 8)
    if len(tail) < n + 8:
        return None
    (csize,) = struct.unpack_from("<Q", tail, n)
    return DataChunk(offset, RECORD.size + length, t0, t1, usize, crc, tail[:n].decode("utf-8", "replace"), csize)


# ------------------------------------------------------------------------------ ROS 1 / ROS 2 bags


class RosbagsBag(Bag):
    """A ROS 1 ``.bag`` file or a ROS 2 bag directory, read with rosbags' readers."""

    def __init__(self, path: Path, fmt: str) -> None:
        super().__init__(path, fmt)
        self._file: Any = None  # ROS 1: rowbag's own handle for the chunks (opened on first read)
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

    def expected_count(self, topic: str, start_ns: int | None, end_ns: int | None) -> int:
        lo, hi = start_ns if start_ns is not None else 0, end_ns if end_ns is not None else 2**63
        if self.format == "rosbag1":
            return sum(sum(1 for ix in self._reader.indexes.get(c.id, []) if lo <= ix.time < hi)
                       for c in self._connections[topic])
        n = 0
        for part in sorted(self.path.iterdir()):
            if part.suffix == ".db3":
                with sqlite3.connect(f"file:{part}?mode=ro", uri=True) as db:
                    n += db.execute("SELECT count(*) FROM messages JOIN topics ON messages.topic_id = topics.id "
                                    "WHERE topics.name = ? AND timestamp >= ? AND timestamp < ?", (topic, lo, hi)).fetchone()[0]
            elif part.suffix == ".mcap":
                with McapBag(part) as sub:
                    n += sub.expected_count(topic, start_ns, end_ns) if topic in sub.topics else 0
        return n

    def _raw(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, bytes | memoryview]]:
        conns = [c for t in topics for c in self._connections[t]]
        if not conns:
            return
        if self.format == "rosbag1":
            yield from self._rosbag1_chunks({c.id: c.topic for c in conns}, start_ns, end_ns)
            return
        it = self._reader.messages(connections=conns, start=start_ns, stop=end_ns)
        yield from self._guarded(((conn.topic, t, data) for conn, t, data in it))

    def _rosbag1_chunks(self, ids: dict[int, str], start_ns: int | None,
                        end_ns: int | None) -> Iterator[tuple[str, int, bytes | memoryview]]:
        """The chunks rosbags' index lists, each read on its own (rowbag.io.rosbag1_records): a
        damaged chunk is skipped with a warning and the stream goes on after it."""
        if self._file is None:
            self._file = open(self.path, "rb")
        f, size = self._file, self.path.stat().st_size
        chunks = [rosbag1_records.Chunk(ci.pos, 0, 0, "", 0, ci.start_time, ci.end_time, dict(ci.connection_counts))
                  for ci in self._reader.chunk_infos]
        yield from rosbag1_stream(self, f, chunks, ids, start_ns, end_ns,
                                   lambda c: rosbag1_records.chunk_at(f, c.offset, size))

    def close(self) -> None:
        self._reader.close()
        if self._file is not None:
            self._file.close()
            self._file = None


def rosbag1_stream(bag: Bag, f: Any, chunks: list[rosbag1_records.Chunk], ids: dict[int, str], start_ns: int | None,
                    end_ns: int | None, header: Callable[[rosbag1_records.Chunk], rosbag1_records.Chunk],
                    ) -> Iterator[tuple[str, int, bytes | memoryview]]:
    """(topic, log time, data) of the ROS 1 ``chunks`` holding connections ``ids`` (id -> topic)
    in the window, in log-time order (``merge_chunks``); ``header(chunk)``: the chunk with its
    record's data offset, length and compression. A chunk that does not read is skipped with a
    counted warning, and the stream goes on."""
    wanted = [c for c in chunks if ids.keys() & c.counts.keys()
              and (start_ns is None or c.message_end_time >= start_ns) and (end_ns is None or c.message_start_time < end_ns)]

    def load(c: rosbag1_records.Chunk) -> list[tuple[int, Any]]:
        try:
            msgs = rosbag1_records.chunk_messages(f, header(c), set(ids), start_ns, end_ns)
        except Exception as exc:  # noqa: BLE001 - a damaged chunk: the others are read
            bag.warnings.warn("corrupt", f"{bag.path}: skipped a damaged chunk at byte {c.offset} "
                              f"({type(exc).__name__}: {exc})".splitlines()[0])
            return []
        return [(t, (ids[cid], t, data)) for cid, t, data in msgs]

    yield from merge_chunks(sorted(wanted, key=lambda c: (c.message_start_time, c.offset)), load)  # type: ignore[arg-type]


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
        from rowbag.io.unclosed import db3_parts, rosbag2_mcap_files

        if db3_parts(path):
            return path, "rosbag2-db3-nometa"
        if rosbag2_mcap_files(path):
            return path, "rosbag2-mcap-nometa"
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
        return path, "rosbag2-db3-nometa"
    raise InputError(f"{path} is not a bag: unrecognised content (expected MCAP, a ROS 1 .bag or a ROS 2 bag directory)")


def open_bag(path: str | os.PathLike[str]) -> Bag:
    """Open any supported recording (format chosen by content); InputError with a clear message."""
    from rowbag.io import unclosed

    target, fmt = detect_format(Path(path))
    if fmt == "mcap":
        return McapBag(target)
    if fmt == "rosbag2-mcap-nometa":
        return unclosed.mcap_storage(target, "metadata", "no metadata.yaml (the recording was not closed)")
    if fmt == "rosbag2-mcap":
        try:
            return RosbagsBag(target, fmt)
        except InputError as exc:  # e.g. a truncated storage file: rowbag's MCAP reader reads what is there
            if exc.__cause__ is None:
                raise
            return unclosed.mcap_storage(target, "storage", f"rosbags cannot read it ({str(exc.__cause__).splitlines()[0]})")
    if fmt == "rosbag2-db3-nometa":  # a bag directory, or one of its storage files, without metadata.yaml
        directory = target if target.is_dir() else target.parent
        parts = unclosed.db3_parts(directory) if target.is_dir() or target.suffix == ".db3" else [target]
        return unclosed.Db3Bag(directory, parts)
    if fmt == "rosbag1":
        try:
            return RosbagsBag(target, fmt)
        except InputError as exc:  # an index that does not read: the chunks may
            if exc.__cause__ is not None:  # rosbags could not open it (not: an empty bag)
                return unclosed.Rosbag1ScanBag(target, str(exc.__cause__).splitlines()[0] or type(exc.__cause__).__name__)
            raise
    return RosbagsBag(target, fmt)

"""Readers for recordings that were not closed, or whose index does not read: what a rover
leaves when the recorder is killed (power lost in the field) or a copy is cut short.

- ``Rosbag1ScanBag``: a ROS 1 ``.bag`` without a readable index, from its chunk records
  (``rowbag.io.rosbag1_records``).
- ``Db3Bag``: a ROS 2 sqlite3 bag directory without metadata.yaml, from its .db3 files.
- ``mcap_storage`` / ``JoinedBag``: a ROS 2 MCAP bag directory without metadata.yaml (or with a
  storage file rosbags cannot read), from its .mcap files with rowbag's MCAP reader.

``rowbag.io.reader.open_bag`` chooses them; every one warns what it could not read.
"""

from __future__ import annotations

import heapq
import re
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import zstandard

from rowbag.errors import InputError
from rowbag.io import rosbag1_records
from rowbag.io.reader import Bag, McapBag, rosbag1_stream, ros2_msgtype

ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


class Rosbag1ScanBag(Bag):
    """A ROS 1 ``.bag`` whose index does not read (not closed, cut short, damaged), read from its
    chunk records (``rowbag.io.rosbag1_records``): every intact chunk's messages, in log-time
    order; each damaged or missing part a counted warning."""

    def __init__(self, path: Path, why: str) -> None:
        super().__init__(path, "rosbag1")
        self._file = open(path, "rb")
        try:
            scan = rosbag1_records.scan(self._file, path.stat().st_size)
        except Exception as exc:  # noqa: BLE001 - a scan that fails is bad input
            self.close()
            raise InputError(f"{path} is not a readable rosbag1 bag: {why}; a scan of its chunks failed "
                             f"({type(exc).__name__}: {exc})".splitlines()[0]) from exc
        self._chunks = scan.chunks
        self._connections = scan.connections
        self.truncated = not scan.indexed
        counts: dict[int, int] = {}
        for c in scan.chunks:
            for cid, n in c.counts.items():
                counts[cid] = counts.get(cid, 0) + n
        n_msgs = sum(counts.values())
        if n_msgs == 0:
            self.close()
            raise InputError(f"{path} is not a readable rosbag1 bag: {why}; no intact chunk holds a message")
        self._start_ns = min(c.message_start_time for c in scan.chunks)
        self._end_ns = max(c.message_end_time for c in scan.chunks)
        by_topic: dict[str, tuple[str, int, bool]] = {}
        self._topic_ids: dict[str, set[int]] = {}
        for cid in sorted(counts):
            conn = scan.connections.get(cid)
            if conn is None:
                self.warnings.warn("data:channel", f"{path}: {counts[cid]} messages of connection {cid} have no "
                                   "connection record; skipped")
                continue
            name = ros2_msgtype(conn.msgtype)
            known = self._register(conn.topic, name, "ros1", "ros1msg", conn.definition)
            prev = by_topic.get(conn.topic)
            by_topic[conn.topic] = (name, counts[cid] + (prev[1] if prev else 0), known if prev is None else prev[2])
            self._topic_ids.setdefault(conn.topic, set()).add(cid)
        self._set_topics(by_topic)
        n_cut = sum(1 for c in scan.chunks if c.cut)
        got = f"read {n_msgs} messages from {len(scan.chunks) - n_cut} intact chunks" + (" and the chunk it ends in" if n_cut else "")
        if scan.indexed:
            self.warnings.warn("index", f"{path}: its index does not read ({why}); {got} by a scan of the file")
        else:
            self.warnings.warn("truncated", f"{path} has no index (the recording was not closed, or the file was cut "
                               f"short): {got} by a scan of the file")
        for at, nxt, reason, cut in scan.breaks:
            kept = next((c for c in scan.chunks if c.cut and c.offset == at), None)
            if nxt is None and cut and kept is not None:
                self.warnings.warn("data:damaged", f"{path}: the file ends inside the chunk at byte {at}; its "
                                   f"{sum(kept.counts.values())} complete messages before the cut are read")
            elif nxt is None and cut:
                self.warnings.warn("data:damaged", f"{path}: the file ends inside the record at byte {at}; "
                                   "its messages are lost")
            else:
                tail = f"reading picked up again at the chunk at byte {nxt}" if nxt is not None else "nothing readable after it"
                self.warnings.warn("data:damaged", f"{path}: a damaged record at byte {at} ({reason}); {tail}")
        for at, reason in scan.damaged:
            self.warnings.warn("corrupt", f"{path}: skipped a damaged chunk at byte {at} ({reason})")

    def expected_count(self, topic: str, start_ns: int | None, end_ns: int | None) -> int:
        ids = self._topic_ids.get(topic, set())
        if start_ns is None and end_ns is None:
            return sum(n for c in self._chunks for cid, n in c.counts.items() if cid in ids)
        lo, hi = start_ns if start_ns is not None else 0, end_ns if end_ns is not None else 2**63 - 1
        return sum(int(np.count_nonzero((t >= lo) & (t < hi))) for c in self._chunks
                   for cid, t in c.times.items() if cid in ids)

    def _raw(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, bytes | memoryview]]:
        ids = {cid: t for t in topics for cid in self._topic_ids.get(t, ())}
        yield from rosbag1_stream(self, self._file, self._chunks, ids, start_ns, end_ns, lambda c: c)

    def close(self) -> None:
        self._file.close()


class Db3Bag(Bag):
    """A ROS 2 sqlite3 bag directory without its metadata.yaml (``ros2 bag record`` writes it when
    it closes the bag: a killed or crashed recording has none), read from its .db3 storage files
    directly: their topics, message definitions (when stored) and messages."""

    def __init__(self, directory: Path, files: list[Path]) -> None:
        super().__init__(directory, "rosbag2-db3")
        self._dbs: list[sqlite3.Connection] = []
        by_topic: dict[str, tuple[str, int, bool]] = {}
        self._ids: list[dict[str, int]] = []  # per file: topic name -> topic id
        self._zstd: list[bool] = []  # per file: messages compressed one by one
        t0, t1 = None, None
        try:
            for part in files:
                db = sqlite3.connect(f"file:{part}?mode=ro", uri=True)
                self._dbs.append(db)
                defs = self._definitions(db)
                ids: dict[str, int] = {}
                stats = {tid: (n, lo, hi) for tid, n, lo, hi in db.execute(
                    "SELECT topic_id, count(*), min(timestamp), max(timestamp) FROM messages GROUP BY topic_id")}
                for tid, name, msgtype, fmt in db.execute("SELECT id, name, type, serialization_format FROM topics"):
                    n, lo, hi = stats.get(tid, (0, None, None))
                    ids[name] = tid
                    enc, text = defs.get(msgtype, ("", ""))
                    known = self._register(name, msgtype, "cdr" if fmt == "cdr" else fmt, enc, text)
                    prev = by_topic.get(name)
                    by_topic[name] = (msgtype, n + (prev[1] if prev else 0), known if prev is None else prev[2])
                    if n:
                        t0, t1 = lo if t0 is None else min(t0, lo), hi if t1 is None else max(t1, hi)
                self._ids.append(ids)
                # ``ros2 bag record --compression-mode message`` stores each message as a zstd
                # frame (said in metadata.yaml, which is missing): told by the frame's magic
                first = db.execute("SELECT data FROM messages LIMIT 1").fetchone()
                self._zstd.append(first is not None and bytes(first[0][:4]) == ZSTD_MAGIC)
        except sqlite3.Error as exc:
            self.close()
            raise InputError(f"{directory} is not a readable rosbag2-db3 bag (no metadata.yaml, and its storage "
                             f"does not read: {exc})".splitlines()[0]) from exc
        self._start_ns, self._end_ns = t0 or 0, t1 or 0
        self._set_topics(by_topic)
        self.warnings.warn("metadata", f"{directory} has no metadata.yaml (the recording was not closed): read "
                           f"{self.message_count} messages from {len(files)} storage file(s) directly")
        self._check_not_empty()

    @staticmethod
    def _definitions(db: sqlite3.Connection) -> dict[str, tuple[str, str]]:
        """type -> (schema encoding, text) from the message_definitions table (ROS 2 Iron and later)."""
        if not db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'message_definitions'").fetchone():
            return {}
        return {t: ({"ros2msg": "ros2msg", "ros2idl": "ros2idl"}.get(enc, ""), text)
                for t, enc, text in db.execute("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")}

    def _query(self, i: int, topics: list[str], lo: int, hi: int, what: str, order: str = "") -> Any:
        """(topic id -> name, cursor over ``what`` of file i's messages of ``topics`` in [lo, hi))."""
        ids = {self._ids[i][t]: t for t in topics if t in self._ids[i]}
        marks = ",".join("?" * len(ids))
        return ids, self._dbs[i].execute(f"SELECT {what} FROM messages WHERE topic_id IN ({marks}) AND timestamp >= ? "
                                         f"AND timestamp < ? {order}", (*ids, lo, hi))

    def expected_count(self, topic: str, start_ns: int | None, end_ns: int | None) -> int:
        lo, hi = start_ns if start_ns is not None else 0, end_ns if end_ns is not None else 2**63 - 1
        return sum(self._query(i, [topic], lo, hi, "count(*)")[1].fetchone()[0] for i in range(len(self._dbs)))

    def _raw(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, bytes]]:
        lo, hi = start_ns if start_ns is not None else 0, end_ns if end_ns is not None else 2**63 - 1

        def rows(i: int) -> Iterator[tuple[str, int, bytes]]:
            ids, cur = self._query(i, topics, lo, hi, "topic_id, timestamp, data", "ORDER BY timestamp, id")
            unzip = zstandard.ZstdDecompressor().decompress if self._zstd[i] else None
            for tid, t, data in cur:
                yield ids[tid], t, unzip(data) if unzip is not None else data

        yield from self._guarded(heapq.merge(*(rows(i) for i in range(len(self._dbs))), key=lambda r: r[1]))

    def close(self) -> None:
        for db in self._dbs:
            db.close()
        self._dbs = []


class JoinedBag(Bag):
    """The storage files of one ROS 2 bag read as one bag without its metadata.yaml (or when
    rosbags cannot read them: a truncated split), each with rowbag's own reader: topics and
    counts summed, messages merged in log-time order."""

    def __init__(self, path: Path, fmt: str, parts: list[Bag]) -> None:
        super().__init__(path, fmt)
        self._parts = parts
        by_topic: dict[str, tuple[str, int, bool]] = {}
        self._owner: dict[str, Bag] = {}
        for part in parts:
            for key, n in part.warnings.counts.items():  # logged when the part was opened
                self.warnings.counts[key] = self.warnings.counts.get(key, 0) + n
                self.warnings.first.setdefault(key, part.warnings.first[key])
            part.warnings = self.warnings
            self.truncated |= part.truncated
            for name, info in part.topics.items():
                prev = by_topic.get(name)
                by_topic[name] = (info.msgtype, info.count + (prev[1] if prev else 0), info.known and (prev is None or prev[2]))
                self._owner.setdefault(name, part)
        full = [p for p in parts if p.message_count]
        self._start_ns = min((p._start_ns for p in full), default=0)
        self._end_ns = max((p._end_ns for p in full), default=0)
        self._set_topics(by_topic)

    def decode(self, topic: str, msgtype: str, data: bytes | memoryview) -> Any:
        return self._owner[topic].decode(topic, msgtype, data)

    def _unknown_reason(self, topic: str) -> str:
        return self._owner[topic]._unknown_reason(topic)

    def expected_count(self, topic: str, start_ns: int | None, end_ns: int | None) -> int:
        return sum(p.expected_count(topic, start_ns, end_ns) for p in self._parts if topic in p.topics)

    def _raw(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, bytes | memoryview]]:
        streams = [p._raw([t for t in topics if t in p.topics], start_ns, end_ns) for p in self._parts]
        yield from heapq.merge(*streams, key=lambda r: r[1])

    @property
    def integrity(self) -> dict[str, Any]:
        each = [p.integrity for p in self._parts]
        checked, units = sum(i["checked"] for i in each), sum(i["units"] for i in each)
        levels = {i["checksums"] for i in each}
        level = levels.pop() if len(levels) == 1 else "partial"
        return {"checksums": level, "checked": checked, "units": units,
                "note": "; ".join(f"{p.path.name}: {i['note']}" for p, i in zip(self._parts, each))}

    def close(self) -> None:
        for p in self._parts:
            p.close()


def rosbag2_mcap_files(directory: Path) -> list[Path]:
    """The .mcap storage files of a ROS 2 bag directory, in split order: files named as
    ``ros2 bag record`` names them (``<name>_0.mcap`` .. ``<name>_<n-1>.mcap``, one name); []
    when the .mcap files there are named otherwise (a folder of separate recordings)."""
    found = [re.fullmatch(r"(.*)_(\d+)", f.stem) for f in directory.glob("*.mcap")]
    if not found or any(m is None for m in found):
        return []
    if len({m.group(1) for m in found}) != 1 or sorted(int(m.group(2)) for m in found) != list(range(len(found))):
        return []
    return sorted(directory.glob("*.mcap"), key=_split_order)


def _split_order(p: Path) -> tuple:
    stem, _, idx = p.stem.rpartition("_")
    return (stem, int(idx)) if idx.isdigit() else (p.stem, -1)


def mcap_storage(directory: Path, key: str, why: str) -> Bag:
    """A ROS 2 MCAP bag directory read from its storage files with rowbag's MCAP reader (which
    reads truncated files as far as they go); ``why``: what stopped the usual route (warning
    ``key``)."""
    files = rosbag2_mcap_files(directory) or sorted(directory.glob("*.mcap"), key=_split_order)
    if not files:
        raise InputError(f"{directory}: {why}; it holds no .mcap storage file")
    parts: list[Bag] = []
    unread: list[str] = []
    for f in files:
        try:
            parts.append(McapBag(f))
        except InputError as exc:  # e.g. the file being written when the recorder stopped, no chunk complete
            if len(files) == 1:
                raise
            unread.append(str(exc))
    if not parts:
        raise InputError(f"{directory}: {why}; none of its {len(files)} MCAP storage files reads ({unread[0]})")
    bag = parts[0] if len(parts) == 1 else JoinedBag(directory, "rosbag2-mcap", parts)
    bag.format = "rosbag2-mcap"
    bag.warnings.warn(key, f"{directory}: {why}; read {len(parts)} of its {len(files)} MCAP storage file(s) directly")
    for message in unread:
        bag.warnings.warn("storage:unread", f"skipped a storage file that does not read: {message}")
    return bag


def db3_parts(directory: Path) -> list[Path]:
    """The .db3 storage files of a bag directory, in split order (name_0, name_1, ..., name_10)."""
    return sorted(directory.glob("*.db3"), key=_split_order)

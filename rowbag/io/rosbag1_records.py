"""ROS 1 bag (format 2.0) records read straight from the file, for bags whose index is missing
or damaged: a recording killed before it closed (power lost in the field, a ``.bag.active``
file), a copy cut short or damaged in the middle.

A ROS 1 bag is a sequence of records (header length, ``name=value`` header fields, data length,
data). Messages and their connection records live in chunk records (compressed with bz2 or lz4,
or not); the index (index data after each chunk, then connection and chunk-info records) is
written at the end, when the recorder closes the bag. ``scan`` walks the records from the start
without the index, decompresses each chunk once to learn its connections, message counts and
time range, and picks up again at the next intact chunk record after damage (``find_chunk``).
ROS 1 bags carry no checksums: a chunk is known to be damaged only when it does not decompress
or its records do not parse.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rowbag.io.compression import decompress, decompress_prefix

MAGIC = b"#ROSBAG V2.0\n"
OP_MESSAGE, OP_BAG_HEADER, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
MAX_HEADER = 1 << 20  # a record header longer than this is damage (real ones are < 200 bytes)
U32 = struct.Struct("<I")


class DamagedRecordError(ValueError):
    """A record (or a chunk's content) that does not parse or decompress."""


class CutRecordError(DamagedRecordError):
    """A record that runs past the end of the file (a recording cut short)."""


@dataclass(frozen=True)
class Connection:
    id: int
    topic: str
    msgtype: str  # ROS 1 name, e.g. sensor_msgs/PointCloud2
    definition: str


@dataclass
class Chunk:
    """A chunk record found by ``scan``, with what its decompressed records hold."""

    offset: int  # byte of the record
    data_offset: int
    data_length: int
    compression: str
    size: int  # uncompressed size from the header
    message_start_time: int = 0  # ns, of its messages (0 when it holds none)
    message_end_time: int = 0
    counts: dict[int, int] = field(default_factory=dict)  # connection id -> messages
    times: dict[int, np.ndarray] = field(default_factory=dict)  # connection id -> log times (ns, int64)
    cut: bool = False  # the file ends inside this record: ``data_length`` is what is there

    @property
    def chunk_start_offset(self) -> int:  # the attribute rowbag.io.reader.merge_chunks orders by
        return self.offset


@dataclass
class Scan:
    chunks: list[Chunk] = field(default_factory=list)
    connections: dict[int, Connection] = field(default_factory=dict)
    damaged: list[tuple[int, str]] = field(default_factory=list)  # (byte, why) of chunks skipped
    # records that do not parse: (byte, the chunk record where the walk picked up again or None,
    # why, whether the record runs past the end of the file)
    breaks: list[tuple[int, int | None, str, bool]] = field(default_factory=list)
    indexed: bool = False  # the index written at close was reached (chunk-info records)


def parse_fields(buf: bytes | memoryview) -> dict[str, bytes]:
    """A record header's ``name=value`` fields."""
    out: dict[str, bytes] = {}
    pos, end = 0, len(buf)
    while pos < end:
        if pos + 4 > end:
            raise DamagedRecordError("header field overruns the header")
        (n,) = U32.unpack_from(buf, pos)
        pos += 4
        if n == 0 or pos + n > end:
            raise DamagedRecordError("header field overruns the header")
        item = bytes(buf[pos:pos + n])
        pos += n
        name, eq, value = item.partition(b"=")
        if not eq:
            raise DamagedRecordError("header field without '='")
        out[name.decode("ascii", "replace")] = value
    return out


def _op(fields: dict[str, bytes]) -> int:
    op = fields.get("op", b"")
    if len(op) != 1:
        raise DamagedRecordError("record without a one-byte op")
    return op[0]


def records(buf: bytes | memoryview, partial: bool = False) -> Iterator[tuple[int, dict[str, bytes], memoryview]]:
    """(op, header fields, data) of the records in a decompressed chunk; raises on damage.
    ``partial``: ``buf`` is the start of a cut chunk (``chunk_content``), whose last, incomplete
    record is left out."""
    view = memoryview(buf)
    pos, end = 0, len(view)
    while pos < end:
        if pos + 4 > end:
            if partial:
                return
            raise DamagedRecordError("record overruns the chunk")
        (hl,) = U32.unpack_from(view, pos)
        if hl > MAX_HEADER:
            raise DamagedRecordError("record overruns the chunk")
        if pos + 8 + hl > end:
            if partial:
                return
            raise DamagedRecordError("record overruns the chunk")
        fields = parse_fields(view[pos + 4:pos + 4 + hl])
        (dl,) = U32.unpack_from(view, pos + 4 + hl)
        start = pos + 8 + hl
        if start + dl > end:
            if partial:
                return
            raise DamagedRecordError("record data overruns the chunk")
        yield _op(fields), fields, view[start:start + dl]
        pos = start + dl


def message_key(fields: dict[str, bytes]) -> tuple[int, int]:
    """(connection id, log time ns) of a message record's header."""
    conn, raw = fields.get("conn", b""), fields.get("time", b"")
    if len(conn) != 4 or len(raw) != 8:
        raise DamagedRecordError("message record without a 4-byte connection id and an 8-byte time")
    sec, nsec = struct.unpack("<II", raw)
    return U32.unpack(conn)[0], sec * 1_000_000_000 + nsec


def connection(fields: dict[str, bytes], data: memoryview) -> Connection:
    raw = fields.get("conn", b"")
    if len(raw) != 4:
        raise DamagedRecordError("connection record without a 4-byte id")
    inner = parse_fields(data)
    topic = (fields.get("topic") or inner.get("topic") or b"").decode("utf-8", "replace")
    return Connection(U32.unpack(raw)[0], topic, inner.get("type", b"").decode("utf-8", "replace"),
                      inner.get("message_definition", b"").decode("utf-8", "replace"))


def chunk_content(f: Any, chunk: Chunk) -> bytes:
    """The decompressed records of ``chunk``; of a ``cut`` one, what its bytes decompress to
    (``compression.decompress_prefix``), to be split with ``records(..., partial=True)``."""
    f.seek(chunk.data_offset)
    data = f.read(chunk.data_length)
    if len(data) != chunk.data_length:
        raise DamagedRecordError("chunk data truncated")
    if chunk.compression not in ("none", "bz2", "lz4"):
        raise DamagedRecordError(f"unsupported chunk compression {chunk.compression!r}")
    if chunk.cut:
        return decompress_prefix(chunk.compression, data, chunk.size, DamagedRecordError)
    return decompress(chunk.compression, data, chunk.size, DamagedRecordError)


def cut_chunk_at(f: Any, pos: int, size: int) -> Chunk | None:
    """The chunk record at ``pos`` that the end of the file (``size``) cuts, when its header is
    whole and well formed, as a ``cut`` Chunk of the data bytes that are there; else None."""
    f.seek(pos)
    head = f.read(4)
    if len(head) < 4:
        return None
    (hl,) = U32.unpack(head)
    if hl > MAX_HEADER or pos + 8 + hl >= size:  # the header, its data length and one byte of data
        return None
    raw = f.read(hl + 4)
    try:
        fields = parse_fields(raw[:hl])
    except (DamagedRecordError, struct.error, UnicodeDecodeError):
        return None
    if not _chunk_fields_ok(fields):
        return None
    start = pos + 8 + hl
    return Chunk(pos, start, size - start, fields["compression"].decode(), U32.unpack(fields["size"])[0], cut=True)


@dataclass(frozen=True)
class _Record:
    op: int
    fields: dict[str, bytes]
    data_offset: int
    data_length: int
    end: int


def _record_at(f: Any, pos: int, size: int) -> _Record:
    f.seek(pos)
    head = f.read(4)
    if len(head) < 4:
        raise CutRecordError("record header beyond the end of the file")
    (hl,) = U32.unpack(head)
    if hl > MAX_HEADER:
        raise DamagedRecordError("implausible record header")
    if pos + 8 + hl > size:
        raise CutRecordError("record header beyond the end of the file")
    raw = f.read(hl + 4)
    fields = parse_fields(raw[:hl])
    (dl,) = U32.unpack_from(raw, hl)
    start = pos + 8 + hl
    if start + dl > size:
        raise CutRecordError("record data beyond the end of the file")
    return _Record(_op(fields), fields, start, dl, start + dl)


def _chunk(pos: int, rec: _Record) -> Chunk:
    return Chunk(pos, rec.data_offset, rec.data_length, rec.fields["compression"].decode(), U32.unpack(rec.fields["size"])[0])


def _chunk_fields_ok(fields: dict[str, bytes]) -> bool:
    return (fields.get("op") == bytes([OP_CHUNK]) and fields.get("compression") in (b"none", b"bz2", b"lz4")
            and len(fields.get("size", b"")) == 4)


def find_chunk(f: Any, start: int, size: int, block: int = 1 << 22) -> int | None:
    """The first byte at or after ``start`` where a chunk record with a well-formed header starts
    (its ``op=\\x05`` field found with bytes.find, the record start searched just before it), or None."""
    needle = b"\x04\x00\x00\x00op=\x05"
    reach = 96  # the op field is one of the chunk header's three fields: the header starts at most
    # 4 bytes (its length) + the other two fields (< 40 bytes) before it
    pos = start
    while pos < size:
        base = max(start, pos - reach)
        f.seek(base)
        buf = f.read(min(pos + block + len(needle), size) - base)
        at = buf.find(needle, pos - base)
        while 0 <= at < pos - base + block:
            for p in range(base + at - 4, max(base + at - reach, start) - 1, -1):
                try:
                    rec = _record_at(f, p, size)
                except (DamagedRecordError, struct.error, UnicodeDecodeError):
                    continue
                if _chunk_fields_ok(rec.fields):
                    return p
            at = buf.find(needle, at + 1)
        pos += block
    return None


def chunk_at(f: Any, pos: int, size: int) -> Chunk:
    """The chunk record at byte ``pos`` (from a bag's index); raises DamagedRecordError."""
    rec = _record_at(f, pos, size)
    if rec.op != OP_CHUNK or not _chunk_fields_ok(rec.fields):
        raise DamagedRecordError(f"no chunk record at byte {pos}")
    return _chunk(pos, rec)


def scan(f: Any, size: int) -> Scan:
    """Walk the bag's records from its start (see the module doc)."""
    out = Scan()
    pos = len(MAGIC)
    prev = pos
    while pos < size:
        try:
            rec = _record_at(f, pos, size)
        except (DamagedRecordError, struct.error, UnicodeDecodeError) as exc:
            nxt = find_chunk(f, prev + 1, size)
            cut = isinstance(exc, CutRecordError)
            out.breaks.append((pos, nxt, str(exc), cut))
            last = out.chunks[-1] if out.chunks and out.chunks[-1].offset == prev else None
            inside = nxt is not None and nxt < pos
            if last is not None and (inside or (last.compression == "none" and not cut)):
                # the chunk record just walked ends in damage or runs into the next chunk record:
                # its length or its bytes are damaged, and an uncompressed chunk would still parse
                # (with wrong bytes in its last message); a compressed one did decompress to its size
                out.chunks.pop()
                out.damaged.append((prev, "its record runs into the next chunk record" if inside
                                    else "the record after it is damaged: its length is not trusted"))
            if nxt is None:
                chunk = cut_chunk_at(f, pos, size) if cut else None
                if chunk is not None:  # the chunk the file ends in: its complete records
                    _add_chunk(f, chunk, out)
                break
            pos = prev = nxt
            continue
        prev = pos
        if rec.op == OP_CHUNK and _chunk_fields_ok(rec.fields):
            _add_chunk(f, _chunk(pos, rec), out)
        elif rec.op == OP_CONNECTION:
            try:
                f.seek(rec.data_offset)
                c = connection(rec.fields, memoryview(f.read(rec.data_length)))
                out.connections.setdefault(c.id, c)
            except (DamagedRecordError, struct.error, UnicodeDecodeError):
                pass  # the chunks' own copies are used
        elif rec.op == OP_CHUNK_INFO:
            out.indexed = True
        pos = rec.end
    return out


def _add_chunk(f: Any, chunk: Chunk, out: Scan) -> None:
    """``chunk`` learned (``_learn``) and listed in ``out`` when it holds messages, or listed as damaged."""
    try:
        _learn(f, chunk, out.connections)
    except (DamagedRecordError, struct.error, UnicodeDecodeError) as exc:
        out.damaged.append((chunk.offset, str(exc)))
    else:
        if chunk.counts:
            out.chunks.append(chunk)


def _learn(f: Any, chunk: Chunk, connections: dict[int, Connection]) -> None:
    """Fill ``chunk``'s counts and time range from its records (and register its connections)."""
    times: list[int] = []
    conns: list[int] = []
    for op, fields, data in records(chunk_content(f, chunk), partial=chunk.cut):
        if op == OP_CONNECTION:
            c = connection(fields, data)
            connections.setdefault(c.id, c)
        elif op == OP_MESSAGE:
            cid, t = message_key(fields)
            conns.append(cid)
            times.append(t)
    if times:
        t, c = np.asarray(times, np.int64), np.asarray(conns, np.int64)
        chunk.message_start_time, chunk.message_end_time = int(t.min()), int(t.max())
        for cid in np.unique(c).tolist():
            chunk.times[cid] = t[c == cid]
            chunk.counts[cid] = int(chunk.times[cid].size)


def chunk_messages(f: Any, chunk: Chunk, ids: set[int], start_ns: int | None,
                   end_ns: int | None) -> list[tuple[int, int, memoryview]]:
    """(connection id, log time ns, data) of ``chunk``'s messages on ``ids`` in the window, file order."""
    out = []
    for op, fields, data in records(chunk_content(f, chunk), partial=chunk.cut):
        if op != OP_MESSAGE:
            continue
        cid, t = message_key(fields)
        if cid in ids and (start_ns is None or t >= start_ns) and (end_ns is None or t < end_ns):
            out.append((cid, t, data))
    return out

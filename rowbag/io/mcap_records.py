"""MCAP records read straight from the file: the footer and its summary CRC, a walk of the data
section record by record, and chunks read, CRC-checked and split into their records.

The data section is what a recorder wrote as it went; the summary (channels, statistics, chunk
indexes) is written at the end and is only a description of it. ``scan_data_section`` walks the
data section without decompressing anything (record headers, chunk headers, message indexes and
top-level schema / channel records), so that rowbag.io.reader can check the summary against it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

try:  # ISA-L's CRC-32: the same checksum as zlib's, ~10x faster (1.4 -> 0.1 ms per 4 MB chunk)
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - isal is a dependency; zlib is the fallback
    from zlib import crc32
from mcap.records import Channel, ChunkIndex, Schema

from rowbag.io.compression import decompress, decompress_prefix

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
OP_DATA_END = 0x0F
KNOWN_OPCODES = frozenset(range(0x01, 0x10))
RECORD = struct.Struct("<BQ")  # opcode, content length
CHUNK = struct.Struct("<QQQII")  # start time, end time, uncompressed size, uncompressed CRC, compression length
MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
FOOTER_SIZE = RECORD.size + 8 + 8 + 4


class DamagedChunkError(ValueError):
    """A chunk record that is truncated, fails its CRC or does not decompress."""


@dataclass(frozen=True)
class Footer:
    summary_start: int
    summary_offset_start: int
    summary_crc: int
    offset: int  # byte offset of the footer record


def read_footer(f: Any, size: int) -> Footer | None:
    """The footer, or None when the file does not end in a footer and the magic (truncated)."""
    if size < len(MAGIC) * 2 + FOOTER_SIZE:
        return None
    f.seek(size - FOOTER_SIZE - len(MAGIC))
    raw = f.read(FOOTER_SIZE + len(MAGIC))
    if raw[-len(MAGIC):] != MAGIC:
        return None
    op, length = RECORD.unpack_from(raw, 0)
    if op != OP_FOOTER or length != 20:
        return None
    start, offset_start, crc = struct.unpack_from("<QQI", raw, RECORD.size)
    footer_at = size - FOOTER_SIZE - len(MAGIC)
    if start > footer_at or offset_start > footer_at:
        return None
    return Footer(start, offset_start, crc, footer_at)


def summary_crc_ok(f: Any, footer: Footer) -> bool | None:
    """Whether the summary section matches the footer's CRC (None: the writer wrote none)."""
    if footer.summary_crc == 0:
        return None
    crc = 0
    if footer.summary_start:
        f.seek(footer.summary_start)
        crc = crc32(f.read(footer.offset - footer.summary_start))
    crc = crc32(struct.pack("<BQQQ", OP_FOOTER, 20, footer.summary_start, footer.summary_offset_start), crc)
    return crc == footer.summary_crc


# ------------------------------------------------------------------------------ data section


@dataclass
class DataChunk:
    """A chunk record found in the data section, with what its message indexes say of it."""

    offset: int
    length: int  # whole record (opcode and length included)
    start_time: int  # from the chunk header
    end_time: int
    uncompressed_size: int
    crc: int  # 0: the writer wrote no checksum
    compression: str
    compressed_size: int
    times: dict[int, np.ndarray] = field(default_factory=dict)  # channel id -> log times (message index records)
    indexed: bool = False  # message index records follow the chunk (or ``times`` were learned)
    learned: bool = False  # ``times`` come from the decompressed messages
    cut: bool = False  # the file ends inside this record: ``length`` is what is there (``read_cut_chunk``)

    def index(self) -> ChunkIndex:
        """As an MCAP ChunkIndex (what the readers plan with); membership from the message indexes."""
        return ChunkIndex(message_start_time=self.start_time, message_end_time=self.end_time,
                          chunk_start_offset=self.offset, chunk_length=self.length,
                          message_index_offsets={cid: 0 for cid in sorted(self.times)}, message_index_length=0,
                          compression=self.compression, compressed_size=self.compressed_size,
                          uncompressed_size=self.uncompressed_size)


@dataclass
class DataSection:
    chunks: list[DataChunk] = field(default_factory=list)
    schemas: dict[int, Schema] = field(default_factory=dict)  # records outside chunks
    channels: dict[int, Channel] = field(default_factory=dict)
    loose_messages: int = 0  # Message records outside chunks
    complete: bool = False  # reached the DataEnd record
    stopped_at: int | None = None  # byte where the walk met damage or the end of the file
    reason: str = ""
    # each damaged record met: (its byte, the chunk record where the walk picked up again or None)
    resumed: list[tuple[int, int | None]] = field(default_factory=list)


def _string(buf: memoryview | bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise ValueError("string overruns its record")
    return bytes(buf[pos:pos + n]).decode("utf-8"), pos + n


def parse_schema(buf: memoryview | bytes) -> Schema:
    (sid,) = struct.unpack_from("<H", buf, 0)
    name, pos = _string(buf, 2)
    encoding, pos = _string(buf, pos)
    (n,) = struct.unpack_from("<I", buf, pos)
    if pos + 4 + n > len(buf):
        raise ValueError("schema data overruns its record")
    return Schema(id=sid, name=name, encoding=encoding, data=bytes(buf[pos + 4:pos + 4 + n]))


def parse_channel(buf: memoryview | bytes) -> Channel:
    cid, sid = struct.unpack_from("<HH", buf, 0)
    topic, pos = _string(buf, 4)
    encoding, pos = _string(buf, pos)
    (n,) = struct.unpack_from("<I", buf, pos)
    end, pos, meta = pos + 4 + n, pos + 4, {}
    if end > len(buf):
        raise ValueError("channel metadata overruns its record")
    while pos < end:
        k, pos = _string(buf, pos)
        v, pos = _string(buf, pos)
        meta[k] = v
    return Channel(id=cid, schema_id=sid, topic=topic, message_encoding=encoding, metadata=meta)


def scan_data_section(f: Any, end: int, resume: list[int] | None = None, truncated: bool = False) -> DataSection:
    """Walk the records from the header to DataEnd (or ``end``) without decompressing. After a
    damaged record the walk picks up again at the next chunk record: one of ``resume`` (the
    summary's chunk indexes) when a chunk is found there, else the next byte run that is a
    complete, self-consistent chunk header (``find_chunk``; a record whose length was damaged, or
    bytes lost in a copy, cost only the chunks they touch, not the rest of the file).
    ``truncated`` (the file has no footer): a chunk record that ``end`` cuts, with no chunk after
    it, is listed as ``cut`` (``_cut_chunk``)."""
    out = DataSection()
    resume = sorted(resume or [])
    pos = len(MAGIC)
    prev = pos  # start of the last record walked: its own length may be what is damaged
    last: DataChunk | None = None
    while True:
        if pos + RECORD.size > end:
            if out.stopped_at is None:
                out.stopped_at, out.reason = pos, "end of file"
            break
        f.seek(pos)
        head = f.read(RECORD.size + CHUNK.size)
        op, length = RECORD.unpack_from(head, 0)
        body = pos + RECORD.size
        if op not in KNOWN_OPCODES or body + length > end:
            nxt = next((r for r in resume if r > pos and _is_chunk_at(f, r, end)), None)
            if nxt is None:
                nxt = find_chunk(f, prev + 1, end)
            if out.stopped_at is None:
                out.stopped_at = pos
                out.reason = "record beyond the end of the file" if op in KNOWN_OPCODES else f"unknown record {op:#x}"
            out.resumed.append((pos, nxt))
            if nxt is None:
                cut = _cut_chunk(f, pos, end) if truncated else None
                if cut is not None:
                    out.chunks.append(cut)
                break
            pos = prev = nxt
            last = None
            continue
        prev = pos
        if op == OP_DATA_END or op == OP_FOOTER:
            out.complete = op == OP_DATA_END
            break
        if op == OP_CHUNK:
            if length < CHUNK.size + 8:
                out.stopped_at, out.reason = pos, f"chunk record too short at byte {pos}"
                break
            t0, t1, size, crc, n = CHUNK.unpack_from(head, RECORD.size)
            f.seek(body + CHUNK.size)
            tail = f.read(n + 8)
            if len(tail) < n + 8:
                out.stopped_at, out.reason = pos, f"chunk record too short at byte {pos}"
                break
            compression = tail[:n].decode("utf-8", "replace")
            (csize,) = struct.unpack_from("<Q", tail, n)
            last = DataChunk(pos, RECORD.size + length, t0, t1, size, crc, compression, csize)
            out.chunks.append(last)
        elif op == OP_MESSAGE_INDEX and last is not None:
            f.seek(body)
            raw = f.read(length)
            if len(raw) >= 6:
                (cid,) = struct.unpack_from("<H", raw, 0)
                (n,) = struct.unpack_from("<I", raw, 2)
                n = min(n, len(raw) - 6) // 16
                entries = np.frombuffer(raw, dtype="<u8", count=2 * n, offset=6).reshape(n, 2)
                last.times[cid] = np.concatenate([last.times.get(cid, np.zeros(0, np.uint64)), entries[:, 0]])
                last.indexed = True
        elif op in (OP_SCHEMA, OP_CHANNEL):
            f.seek(body)
            raw = f.read(length)
            try:
                if op == OP_SCHEMA:
                    s = parse_schema(raw)
                    out.schemas[s.id] = s
                else:
                    c = parse_channel(raw)
                    out.channels[c.id] = c
            except (ValueError, struct.error, UnicodeDecodeError):
                pass  # a damaged top-level record: the summary's copy (or the chunk's) is used
        elif op == OP_MESSAGE:
            out.loose_messages += 1
        if op != OP_MESSAGE_INDEX:
            last = last if op in (OP_CHUNK,) else None
        pos = body + length
    return out


def _cut_chunk(f: Any, pos: int, end: int) -> DataChunk | None:
    """The chunk record at ``pos`` that the end of the file (``end``) cuts, when its header is
    whole and self-consistent (known compression, compressed size = record length - header: a
    cut, not a damaged length field), as a ``DataChunk`` of the bytes that are there; else None."""
    f.seek(pos)
    head = f.read(min(_CHUNK_MIN + 4, end - pos))  # the header with a compression string of up to 4 bytes
    if len(head) < _CHUNK_MIN:
        return None
    _op, length = RECORD.unpack_from(head, 0)
    if not _chunk_header_ok(head, 0, pos + RECORD.size + length, pos):
        return None
    t0, t1, size, crc, n = CHUNK.unpack_from(head, RECORD.size)
    if pos + _CHUNK_MIN + n >= end:  # not one byte of data
        return None
    (csize,) = struct.unpack_from("<Q", head, RECORD.size + CHUNK.size + n)
    return DataChunk(pos, end - pos, t0, t1, size, crc, COMPRESSIONS[n].decode(), csize, cut=True)


COMPRESSIONS = {0: b"", 3: b"lz4", 4: b"zstd"}  # compression string length -> the string MCAP writers use
_CHUNK_MIN = RECORD.size + CHUNK.size + 8  # a chunk record's fixed part (empty compression string)


def _chunk_header_ok(buf: bytes, p: int, end: int, base: int) -> bool:
    """Whether ``buf[p:]`` (file byte ``base + p``) starts a chunk record whose fields agree with
    each other: known compression, compressed size = record length - header, times in order, an
    uncompressed chunk's two sizes equal, and the record ends at ``end`` or before a record."""
    if p + _CHUNK_MIN > len(buf):
        return False
    op, length = RECORD.unpack_from(buf, p)
    t0, t1, usize, _crc, n = CHUNK.unpack_from(buf, p + RECORD.size)
    name = COMPRESSIONS.get(n)
    at = p + RECORD.size + CHUNK.size
    if op != OP_CHUNK or name is None or at + n + 8 > len(buf) or bytes(buf[at:at + n]) != name or t0 > t1:
        return False
    (csize,) = struct.unpack_from("<Q", buf, at + n)
    stop = base + p + RECORD.size + length
    if csize != length - CHUNK.size - n - 8 or stop > end or (n == 0 and usize != csize):
        return False
    return True


def find_chunk(f: Any, start: int, end: int, block: int = 1 << 22) -> int | None:
    """The first byte at or after ``start`` (and before ``end``) where a self-consistent chunk
    record starts and is followed by a known record (or ``end``), or None. Candidates (an 0x06
    byte with a compression-string length of 0, 3 or 4 at its offset) are found with numpy per
    block of the file; only those are parsed."""
    pos = start
    n_off = RECORD.size + CHUNK.size - 4  # offset of the compression string's length
    while pos + _CHUNK_MIN <= end:
        f.seek(pos)
        buf = f.read(min(block + 64, end - pos))
        a = np.frombuffer(buf, np.uint8)
        last = min(block, len(buf) - _CHUNK_MIN + 1)
        cand = np.flatnonzero(a[:last] == OP_CHUNK)
        if cand.size:
            n = a[cand[:, None] + np.arange(n_off, n_off + 4)].copy().view("<u4").ravel()
            for p in cand[np.isin(n, (0, 3, 4))].tolist():
                if not _chunk_header_ok(buf, p, end, pos):
                    continue
                (length,) = struct.unpack_from("<Q", buf, p + 1)
                after = pos + p + RECORD.size + length
                if after == end or _record_at(f, after, end, KNOWN_OPCODES):
                    return pos + p
        pos += block
    return None


def _record_at(f: Any, pos: int, end: int, ops: frozenset[int], min_length: int = 0) -> bool:
    """Whether a record of one of ``ops`` starts at ``pos`` and ends by ``end``."""
    if pos + RECORD.size + min_length > end:
        return False
    f.seek(pos)
    op, length = RECORD.unpack(f.read(RECORD.size))
    return op in ops and pos + RECORD.size + length <= end


def _is_chunk_at(f: Any, pos: int, end: int) -> bool:
    return _record_at(f, pos, end, frozenset((OP_CHUNK,)), CHUNK.size)


# ---------------------------------------------------------------------------------- chunks


def read_chunk_records(f: Any, index: Any) -> memoryview:
    """The decompressed, CRC-checked record area of one chunk (``index``: a ChunkIndex or
    DataChunk-like object with chunk_start_offset / chunk_length): one read and one
    decompression (into a fresh buffer: message views into it stay valid), no per-record copies."""
    offset = index.chunk_start_offset
    f.seek(offset)
    raw = memoryview(f.read(index.chunk_length))
    if len(raw) < RECORD.size + CHUNK.size:
        raise DamagedChunkError("chunk record truncated")
    opcode, _length = RECORD.unpack_from(raw, 0)
    if opcode != OP_CHUNK:
        raise DamagedChunkError(f"no chunk record at byte {offset} (opcode {opcode:#x})")
    _t0, _t1, size, crc, n = CHUNK.unpack_from(raw, RECORD.size)
    pos = RECORD.size + CHUNK.size
    compression = bytes(raw[pos:pos + n]).decode("utf-8", "replace")
    if pos + n + 8 > len(raw):
        raise DamagedChunkError("chunk header truncated")
    (n_data,) = struct.unpack_from("<Q", raw, pos + n)
    pos += n + 8
    data = raw[pos:pos + n_data]
    if len(data) != n_data:
        raise DamagedChunkError("chunk data truncated")
    if compression not in ("zstd", "lz4", ""):
        raise DamagedChunkError(f"unsupported chunk compression {compression!r}")
    out = decompress(compression, data, size, DamagedChunkError)
    if crc != 0 and (actual := crc32(out)) != crc:  # zstd / lz4 frames as written carry no checksum of their own
        raise DamagedChunkError(f"crc validation failed in Chunk, expected: {crc}, calculated: {actual}")
    return memoryview(out)


def read_cut_chunk(f: Any, chunk: DataChunk) -> memoryview:
    """The records area of a chunk that the end of the file cuts (``chunk.cut``), decompressed as
    far as its compressed bytes go (zstd / lz4: whole blocks); not CRC-checked (the checksum
    covers the whole chunk). ``split_chunk(..., partial=True)`` takes its complete records."""
    f.seek(chunk.offset)
    raw = f.read(chunk.length)
    data = raw[_CHUNK_MIN + len(chunk.compression):]  # after the header and its compression string
    return memoryview(decompress_prefix(chunk.compression, data, chunk.uncompressed_size, DamagedChunkError))


@dataclass
class ChunkRecords:
    """The records of one decompressed chunk."""

    messages: list[tuple[int, int, int, memoryview]]  # (channel id, sequence, log time, data), file order
    schemas: dict[int, Schema]
    channels: dict[int, Channel]


def split_chunk(records: memoryview, partial: bool = False) -> ChunkRecords:
    """Messages (as views), schema and channel records of a decompressed chunk, in file order;
    ``partial``: the records area is a prefix (``read_cut_chunk``), whose last, incomplete record
    is left out."""
    msgs: list[tuple[int, int, int, memoryview]] = []
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    pos, end = 0, len(records)
    while pos < end:
        if pos + RECORD.size > end:
            if partial:
                break
            raise DamagedChunkError("record header overruns the chunk")
        opcode, length = RECORD.unpack_from(records, pos)
        pos += RECORD.size
        if pos + length > end:
            if partial:
                break
            raise DamagedChunkError("record overruns the chunk")
        if opcode == OP_MESSAGE:
            if length < MESSAGE.size:
                raise DamagedChunkError("message record too short")
            channel, seq, log_time, _pub = MESSAGE.unpack_from(records, pos)
            msgs.append((channel, seq, log_time, records[pos + MESSAGE.size:pos + length]))
        elif opcode in (OP_SCHEMA, OP_CHANNEL):
            try:
                if opcode == OP_SCHEMA:
                    s = parse_schema(records[pos:pos + length])
                    schemas[s.id] = s
                else:
                    c = parse_channel(records[pos:pos + length])
                    channels[c.id] = c
            except (ValueError, struct.error, UnicodeDecodeError) as exc:
                raise DamagedChunkError(f"malformed {'schema' if opcode == OP_SCHEMA else 'channel'} record") from exc
        pos += length
    return ChunkRecords(msgs, schemas, channels)


def chunk_bytes(f: Any, offset: int, length: int) -> bytes:
    """The raw bytes of one record (to compare two chunks byte for byte)."""
    f.seek(offset)
    return f.read(length)

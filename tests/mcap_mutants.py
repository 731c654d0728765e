"""Deterministic damaged copies of a small MCAP bag (the fuzz test's inputs).

``mutants(data, seed)`` yields (name, bytes): truncations, bytes lost or junk added in the data
section, byte flips in chunk records, in message indexes and in the summary, and structural edits written with valid checksums (what a
buggy writer or a bad copy produces, which no CRC catches): a chunk duplicated and indexed, two
chunks swapped, a message record duplicated or two swapped inside a chunk, summary statistics,
channels and chunk indexes that lie.
"""

from __future__ import annotations

import dataclasses
import struct
import zlib
from collections.abc import Iterator
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.reader import SeekingReader

MAGIC = b"\x89MCAP0\r\n"
REC = struct.Struct("<BQ")
DATA_END_SIZE = 9 + 4


@dataclasses.dataclass
class Layout:
    """Where the records of an intact MCAP written by rowbag.io.mcap_writer are."""

    summary: Any  # mcap Summary
    summary_start: int
    chunks: list[tuple[int, int]]  # (offset, length) of each chunk record with its message indexes
    chunk_records: list[tuple[int, int]]  # (offset, length) of the chunk record alone
    message_indexes: list[tuple[int, int]]  # (offset, length) of each message index record


def layout(data: bytes) -> Layout:
    import io

    summary = SeekingReader(io.BytesIO(data)).get_summary()
    start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    pos, chunks, chunk_records, indexes = len(MAGIC), [], [], []
    while pos < start:
        op, n = REC.unpack_from(data, pos)
        if op == 0x06:
            chunks.append([pos, REC.size + n])
            chunk_records.append((pos, REC.size + n))
        elif op == 0x07:
            chunks[-1][1] = pos + REC.size + n - chunks[-1][0]
            indexes.append((pos, REC.size + n))
        elif op == 0x0F:
            break
        pos += REC.size + n
    return Layout(summary, start, [tuple(c) for c in chunks], chunk_records, indexes)


def assemble(data_section: bytes, summary: Any, chunk_indexes: list[Any], statistics: Any, channels: dict | None = None) -> bytes:
    """``data_section`` (header .. DataEnd) with a summary of these records and a valid summary CRC."""
    b = RecordBuilder()
    for s in summary.schemas.values():
        s.write(b)
    for c in (channels if channels is not None else summary.channels).values():
        c.write(b)
    statistics.write(b)
    for ci in chunk_indexes:
        ci.write(b)
    body = b.end()
    start = len(data_section)
    prefix = struct.pack("<BQQQ", 0x02, 20, start, 0)
    crc = zlib.crc32(prefix, zlib.crc32(body))
    return data_section + body + prefix + struct.pack("<I", crc) + MAGIC


def _rechunk(data: bytes, lay: Layout, k: int, edit: Any) -> bytes:
    """The file with chunk ``k``'s messages edited by ``edit(records) -> records`` (a list of raw
    record bytes), recompressed with a valid CRC, and its message indexes and summary rebuilt."""
    off, length = lay.chunk_records[k]
    t0, t1, _size, _crc, n = struct.unpack_from("<QQQII", data, off + REC.size)
    comp = data[off + REC.size + 32:off + REC.size + 32 + n].decode()
    (clen,) = struct.unpack_from("<Q", data, off + REC.size + 32 + n)
    raw = data[off + REC.size + 40 + n:off + REC.size + 40 + n + clen]
    plain = zstandard.ZstdDecompressor().decompress(raw, max_output_size=_size) if comp == "zstd" else raw
    recs, pos = [], 0
    while pos < len(plain):
        op, m = REC.unpack_from(plain, pos)
        recs.append(plain[pos:pos + REC.size + m])
        pos += REC.size + m
    recs = edit(recs)
    plain = b"".join(recs)
    comp_data = zstandard.ZstdCompressor().compress(plain) if comp == "zstd" else plain
    times, index, p = [], {}, 0
    for r in recs:
        if r[0] == 0x05:
            cid, _seq, t = struct.unpack_from("<HIQ", r, REC.size)
            index.setdefault(cid, []).append((t, p))
            times.append(t)
        p += len(r)
    body = struct.pack("<QQQII", min(times), max(times), len(plain), zlib.crc32(plain), len(comp)) + comp.encode() \
        + struct.pack("<Q", len(comp_data)) + comp_data
    chunk = REC.pack(0x06, len(body)) + body
    mi = b""
    for cid in sorted(index):
        entries = b"".join(struct.pack("<QQ", t, q) for t, q in sorted(index[cid]))
        mi += REC.pack(0x07, 2 + 4 + len(entries)) + struct.pack("<HI", cid, len(entries)) + entries
    c_off, c_len = lay.chunks[k]
    section = data[:c_off] + chunk + mi + data[c_off + c_len:lay.summary_start]
    return _reindex(section, lay.summary)


def _reindex(section: bytes, summary: Any) -> bytes:
    """A consistent summary (chunk indexes, statistics) for an edited data section."""
    from mcap.records import ChunkIndex

    pos, cis, counts, t_all = len(MAGIC), [], {}, []
    cur = None
    while pos < len(section):
        op, n = REC.unpack_from(section, pos)
        if op == 0x06:
            t0, t1, size, _crc, m = struct.unpack_from("<QQQII", section, pos + REC.size)
            comp = section[pos + REC.size + 32:pos + REC.size + 32 + m].decode()
            (clen,) = struct.unpack_from("<Q", section, pos + REC.size + 32 + m)
            cur = ChunkIndex(message_start_time=t0, message_end_time=t1, chunk_start_offset=pos, chunk_length=REC.size + n,
                             message_index_offsets={}, message_index_length=0, compression=comp, compressed_size=clen,
                             uncompressed_size=size)
            cis.append(cur)
            t_all += [t0, t1]
        elif op == 0x07 and cur is not None:
            cid, blen = struct.unpack_from("<HI", section, pos + REC.size)
            cur.message_index_offsets[cid] = pos
            cur.message_index_length += REC.size + n
            counts[cid] = counts.get(cid, 0) + blen // 16
        elif op == 0x0F:
            break
        pos += REC.size + n
    st = dataclasses.replace(summary.statistics, channel_message_counts=counts, message_count=sum(counts.values()),
                             chunk_count=len(cis), message_start_time=min(t_all), message_end_time=max(t_all))
    return assemble(section, summary, cis, st)


def mutants(data: bytes, seed: int = 0, flips: int = 75, cuts: int = 40) -> Iterator[tuple[str, bytes]]:
    rng = np.random.default_rng(seed)
    lay = layout(data)
    n_chunks = len(lay.chunks)
    # truncations anywhere (the footer, the summary, a chunk, a message index, the header)
    for cut in sorted(rng.choice(np.arange(8, len(data) - 1), cuts, replace=False)):
        yield f"cut@{cut}", data[:cut]
    # bytes lost (a bad copy) or junk added in the middle: the footer's summary offset then misses
    for _ in range(cuts // 4):
        at, n = int(rng.integers(len(MAGIC) + 1, lay.summary_start)), int(rng.integers(1, 300))
        yield f"hole@{at}+{n}", data[:at] + data[at + n:]
        yield f"junk@{at}+{n}", data[:at] + rng.integers(0, 256, n, dtype=np.uint8).tobytes() + data[at:]
    # byte flips: in chunk records (header, compressed data), message indexes, the summary
    regions = {"chunk": lay.chunk_records, "msgindex": lay.message_indexes,
               "summary": [(lay.summary_start, len(data) - lay.summary_start - 8)]}
    for kind, count in (("chunk", flips), ("msgindex", flips // 3), ("summary", flips)):
        for _ in range(count):
            off, length = regions[kind][rng.integers(len(regions[kind]))]
            at = int(off + rng.integers(length))
            bad = bytearray(data)
            bad[at] ^= 1 << int(rng.integers(8))
            yield f"flip-{kind}@{at}", bytes(bad)
    section = data[:lay.summary_start]
    body_end = len(section) - DATA_END_SIZE
    # a chunk copied (with its message indexes) before DataEnd and indexed
    for k in range(n_chunks):
        off, length = lay.chunks[k]
        yield f"dup-chunk-indexed{k}", _reindex(section[:body_end] + section[off:off + length] + section[body_end:], lay.summary)
        unindexed = section[:body_end] + section[off:off + length] + section[body_end:]
        yield f"dup-chunk-unindexed{k}", unindexed + data[lay.summary_start:]  # old summary: offsets still valid
        yield f"dup-chunk-nosummary{k}", unindexed
    # two neighbouring chunks swapped (consistent indexes): the same messages
    for k in range(n_chunks - 1):
        (a, la), (b, lb) = lay.chunks[k], lay.chunks[k + 1]
        swapped = section[:a] + section[b:b + lb] + section[a:a + la] + section[b + lb:]
        yield f"swap-chunks{k}", _reindex(swapped, lay.summary)
    # inside a chunk, written with a valid CRC: a message record duplicated; two swapped
    for k in range(n_chunks):
        def dup(recs: list[bytes]) -> list[bytes]:
            i = next(j for j, r in enumerate(recs) if r[0] == 0x05)
            return recs[:i + 1] + [recs[i]] + recs[i + 1:]

        def swap(recs: list[bytes]) -> list[bytes]:
            idx = [j for j, r in enumerate(recs) if r[0] == 0x05]
            if len(idx) > 1:
                i, j = idx[0], idx[-1]
                recs = list(recs)
                recs[i], recs[j] = recs[j], recs[i]
            return recs

        yield f"dup-message{k}", _rechunk(data, lay, k, dup)
        yield f"swap-messages{k}", _rechunk(data, lay, k, swap)
    # summaries that lie, with a valid summary CRC
    s, st = lay.summary, lay.summary.statistics
    cis = list(s.chunk_indexes)
    yield "stats-start+3s", assemble(section, s, cis, dataclasses.replace(st, message_start_time=st.message_start_time + 3_000_000_000))
    yield "stats-end-1s", assemble(section, s, cis, dataclasses.replace(st, message_end_time=st.message_end_time - 1_000_000_000))
    for cid in sorted(st.channel_message_counts):
        counts = dict(st.channel_message_counts)
        counts[cid] += 7
        yield f"stats-count{cid}", assemble(section, s, cis, dataclasses.replace(st, channel_message_counts=counts,
                                                                                  message_count=st.message_count + 7))
        channels = {k: v for k, v in s.channels.items() if k != cid}
        yield f"summary-no-channel{cid}", assemble(section, s, cis, st, channels)
        ch = s.channels[cid]
        renamed = dict(s.channels)
        renamed[cid] = dataclasses.replace(ch, topic=ch.topic[:-1] + chr(ord(ch.topic[-1]) ^ 1))
        yield f"summary-renamed-channel{cid}", assemble(section, s, cis, st, renamed)
    for k in range(n_chunks):
        yield f"index-missing-chunk{k}", assemble(section, s, cis[:k] + cis[k + 1:], st)
        yield f"index-twice-chunk{k}", assemble(section, s, cis + [cis[k]], st)
        shifted = dataclasses.replace(cis[k], message_start_time=cis[k].message_start_time + 500_000_000)
        yield f"index-shifted-chunk{k}", assemble(section, s, cis[:k] + [shifted] + cis[k + 1:], st)

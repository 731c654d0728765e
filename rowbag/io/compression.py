"""Chunk decompression shared by the MCAP and ROS 1 bag readers: one call per chunk, the library
errors of damaged data turned into the reader's own error, the size checked against the header."""

from __future__ import annotations

import bz2
from collections.abc import Callable
from typing import Any

import lz4.frame
import zstandard

# compression -> f(data, size): the whole stream, or (_PREFIX) what the start of a cut one gives
_WHOLE: dict[str, Callable[[Any, int], Any]] = {
    "zstd": lambda data, size: zstandard.ZstdDecompressor().decompress(data, max_output_size=size),
    "lz4": lambda data, size: lz4.frame.decompress(data),
    "bz2": lambda data, size: bz2.decompress(data),
}
_PREFIX: dict[str, Callable[[Any, int], Any]] = {  # streaming decompressors: their whole blocks
    "zstd": lambda data, size: zstandard.ZstdDecompressor().decompressobj().decompress(bytes(data)),
    "lz4": lambda data, size: lz4.frame.LZ4FrameDecompressor().decompress(bytes(data)),
    "bz2": lambda data, size: bz2.BZ2Decompressor().decompress(bytes(data)),
}


def _run(table: dict[str, Callable[[Any, int], Any]], compression: str, data: Any, size: int,
         error: type[Exception], what: str) -> Any:
    if compression in ("", "none"):
        return data
    if compression not in table:
        raise error(f"unsupported chunk compression {compression!r}")
    try:
        return table[compression](data, size)
    except Exception as exc:  # noqa: BLE001 - zstd / lz4 / bz2 errors on damaged data
        raise error(f"{what} does not decompress ({type(exc).__name__}: {exc})".splitlines()[0]) from exc


def decompress(compression: str, data: Any, size: int, error: type[Exception]) -> Any:
    """``data`` decompressed (``compression``: zstd, lz4, bz2, or "" / "none" for stored data);
    raises ``error`` when it does not decompress, or not to ``size`` bytes."""
    out = _run(_WHOLE, compression, data, size, error, "chunk")
    if len(out) != size:
        raise error(f"chunk decompressed to {len(out)} bytes, its header says {size}")
    return out


def decompress_prefix(compression: str, data: Any, size: int, error: type[Exception]) -> bytes:
    """What the start of a cut compressed stream ``data`` decompresses to (zstd / lz4 / bz2: its
    whole blocks; stored data as it is), at most ``size`` bytes; raises ``error`` when even that fails."""
    return bytes(_run(_PREFIX, compression, data, size, error, "cut chunk"))[:size]

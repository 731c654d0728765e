"""Chunk decompression shared by the MCAP and ROS 1 bag readers: one call per chunk, the library
errors of damaged data turned into the reader's own error, the size checked against the header."""

from __future__ import annotations

import bz2
from typing import Any

import lz4.frame
import zstandard


def decompress(compression: str, data: Any, size: int, error: type[Exception]) -> Any:
    """``data`` decompressed (``compression``: zstd, lz4, bz2, or "" / "none" for stored data);
    raises ``error`` when it does not decompress, or not to ``size`` bytes."""
    try:
        if compression in ("", "none"):
            out = data
        elif compression == "zstd":
            out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        elif compression == "lz4":
            out = lz4.frame.decompress(data)
        elif compression == "bz2":
            out = bz2.decompress(data)
        else:
            raise error(f"unsupported chunk compression {compression!r}")
    except error:
        raise
    except Exception as exc:  # noqa: BLE001 - zstd / lz4 / bz2 errors on damaged data
        raise error(f"chunk does not decompress ({type(exc).__name__}: {exc})".splitlines()[0]) from exc
    if len(out) != size:
        raise error(f"chunk decompressed to {len(out)} bytes, its header says {size}")
    return out


def decompress_prefix(compression: str, data: Any, size: int, error: type[Exception]) -> bytes:
    """What the start of a cut compressed stream ``data`` decompresses to (zstd / lz4 / bz2: its
    whole blocks; stored data as it is), at most ``size`` bytes; raises ``error`` when even that fails."""
    try:
        if compression in ("", "none"):
            out = bytes(data)
        elif compression == "zstd":
            out = zstandard.ZstdDecompressor().decompressobj().decompress(bytes(data))
        elif compression == "lz4":
            out = lz4.frame.LZ4FrameDecompressor().decompress(bytes(data))
        elif compression == "bz2":
            out = bz2.BZ2Decompressor().decompress(bytes(data))
        else:
            raise error(f"unsupported chunk compression {compression!r}")
    except error:
        raise
    except Exception as exc:  # noqa: BLE001 - zstd / lz4 / bz2 errors on damaged data
        raise error(f"cut chunk does not decompress ({type(exc).__name__}: {exc})".splitlines()[0]) from exc
    return out[:size]

"""A bag's identity: a content hash that names the recorded bytes, whatever the file is called.

Used to tell whether outputs were made from this bag (``summary.json`` ``bag.sha256``): an
``evaluate --replay`` directory from another bag, or a finished replay that need not be redone.
A ROS 2 bag directory hashes its files in name order, each with its relative name.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_BLOCK = 1 << 20


def _files(path: Path) -> list[Path]:
    if path.is_dir():
        return sorted(p for p in path.rglob("*") if p.is_file())
    return [path]


def bag_size(path: str | Path) -> int:
    """Bytes of the bag (all files of a bag directory)."""
    return sum(p.stat().st_size for p in _files(Path(path)))


def bag_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of the bag's content; for a directory, of each file's relative name and bytes."""
    root = Path(path)
    h = hashlib.sha256()
    for f in _files(root):
        if root.is_dir():
            h.update(f.relative_to(root).as_posix().encode() + b"\0")
        with f.open("rb") as fh:
            while block := fh.read(_BLOCK):
                h.update(block)
    return h.hexdigest()

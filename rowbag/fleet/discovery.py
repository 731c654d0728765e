"""Which bags a command line names: files, ROS 2 bag directories, and every bag found
recursively under a directory (a fleet layout such as ``fleet/2024-06-03/robotA/x.mcap``).

A directory holding ``metadata.yaml`` (or .db3 storage files) is one ROS 2 bag and is not
descended into; hidden entries and rowbag's own output directories (``summary.json`` or
``frames.csv`` inside) are skipped. Each bag gets an output name: its path below the directory given, without the bag
suffix (``2024-06-03/robotA/x``), or its stem when the bag itself was named.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from rowbag.errors import InputError

BAG_SUFFIXES = (".mcap", ".bag", ".db3")
OUTPUT_MARKERS = ("summary.json", "frames.csv")  # a directory holding one of these is a rowbag output


@dataclass(frozen=True)
class FoundBag:
    path: Path
    name: str  # output sub-path (posix), unique among the bags of one command line


def is_rosbag2_dir(path: Path) -> bool:
    """A ROS 2 bag directory: metadata.yaml, or without it (a recording that was not closed)
    sqlite3 storage files or MCAP ones named ``<directory>_<n>.mcap``."""
    from rowbag.io.unclosed import rosbag2_mcap_files

    return path.is_dir() and ((path / "metadata.yaml").is_file() or any(path.glob("*.db3")) or bool(rosbag2_mcap_files(path)))


def _stem(name: str) -> str:
    suffix = Path(name).suffix
    return name[: -len(suffix)] if suffix in BAG_SUFFIXES else name


def _walk(root: Path) -> list[Path]:
    """Bags under ``root`` in sorted path order (directories pruned as described above)."""
    found: list[Path] = []
    for here, dirs, files in os.walk(root, followlinks=True):
        base = Path(here)
        keep = []
        for d in sorted(dirs):
            if d.startswith("."):
                continue
            sub = base / d
            if is_rosbag2_dir(sub):
                found.append(sub)
            elif not any((sub / m).is_file() for m in OUTPUT_MARKERS):
                keep.append(d)
        dirs[:] = keep
        if base != root and any(m in files for m in OUTPUT_MARKERS):
            continue
        found.extend(base / f for f in sorted(files)
                     if not f.startswith(".") and Path(f).suffix in BAG_SUFFIXES and f != "replay.mcap")
    return sorted(found)


def find_bags(inputs: list[Path]) -> list[FoundBag]:
    """The bags of a command line, in order (directories contribute theirs recursively)."""
    out: list[FoundBag] = []
    seen: set[str] = set()

    def add(path: Path, name: str) -> None:
        unique, i = name, 2
        while unique in seen:
            unique, i = f"{name}_{i}", i + 1
        seen.add(unique)
        out.append(FoundBag(path, unique))

    for p in inputs:
        if not p.exists():
            raise InputError(f"bag not found: {p}")
        if p.is_dir() and not is_rosbag2_dir(p):
            found = _walk(p)
            if not found:
                raise InputError(f"directory {p} holds no bags (*.mcap, *.bag, rosbag2 directories), "
                                 "also in its sub-directories")
            for b in found:
                add(b, _stem(b.relative_to(p).as_posix()))
        else:
            add(p, _stem(p.name))
    return out


def names_a_directory(inputs: list[Path]) -> bool:
    """Whether a plain directory (not one ROS 2 bag) is among the inputs: outputs then go to one
    sub-directory per bag even when it holds a single bag."""
    return any(p.is_dir() and not is_rosbag2_dir(p) for p in inputs)

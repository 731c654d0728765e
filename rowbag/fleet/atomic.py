"""Outputs that appear complete or not at all, and whether a finished one can be reused.

A bag's outputs are written into a staging directory beside the target
(``.NAME.rowbag-tmp-PID-RANDOM``) and moved into place when complete: a new target is one
``rename``; into an existing directory the files are moved one by one, ``summary.json`` (the
mark of a complete result) removed first and moved last. A failed or interrupted bag removes
its staging directory; one left by a killed worker is removed by the run that owns the target
(``remove_stale``), never read as a result.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

COMPLETE_MARK = "summary.json"  # written last: its presence (and content) says the outputs are complete
STAGING_TAG = ".rowbag-tmp-"


def staging_glob(target: Path) -> str:
    return f".{target.name}{STAGING_TAG}*"


@contextmanager
def staged_output(target: Path) -> Iterator[Path]:
    """A fresh staging directory for ``target``; published on success, removed on any failure
    (Ctrl-C included)."""
    target = Path(target)
    created = [p for p in [target.parent, *target.parent.parents] if not p.exists()]
    target.parent.mkdir(parents=True, exist_ok=True)
    work = target.parent / f".{target.name}{STAGING_TAG}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    work.mkdir()
    try:
        yield work
        publish(work, target)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        for p in created:  # the parents made for it, deepest first, if nothing else is in them
            try:
                p.rmdir()
            except OSError:
                break
        raise


def publish(work: Path, target: Path) -> None:
    """Move the complete outputs in ``work`` to ``target`` (see the module docstring)."""
    try:
        work.rename(target)  # atomic when the target does not exist (or is an empty directory)
        return
    except OSError:
        if not target.is_dir():
            raise
    (target / COMPLETE_MARK).unlink(missing_ok=True)
    names = sorted(p.name for p in work.iterdir())
    for name in [n for n in names if n != COMPLETE_MARK] + [n for n in names if n == COMPLETE_MARK]:
        dst = target / name
        if dst.is_dir() and not dst.is_symlink():
            shutil.rmtree(dst)
        os.replace(work / name, dst)
    work.rmdir()


def remove_stale(target: Path) -> int:
    """Remove staging directories of ``target`` left by killed workers; returns how many."""
    target = Path(target)
    if not target.parent.is_dir():
        return 0
    stale = list(target.parent.glob(staging_glob(target)))
    for d in stale:
        shutil.rmtree(d, ignore_errors=True)
    return len(stale)


def read_summary(outdir: Path) -> dict[str, Any] | None:
    try:
        doc = json.loads((Path(outdir) / COMPLETE_MARK).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def finished_summary(outdir: Path, bag: Path, config_hash: str, files: tuple[str, ...],
                     window: dict[str, float | None]) -> dict[str, Any] | None:
    """The summary of a complete earlier replay of this very bag content with this configuration
    (config hash, rowbag version, time window) and all of ``files``; None when it must be redone.
    The bag is hashed only when its size matches the recorded one."""
    from rowbag import __version__
    from rowbag.identity import bag_sha256, bag_size

    s = read_summary(outdir)
    if s is None or s.get("config_hash") != config_hash or s.get("rowbag_version") != __version__:
        return None
    recorded = s.get("bag") or {}
    if recorded.get("window", {"start_s": None, "end_s": None}) != window:
        return None
    if not all((Path(outdir) / f).is_file() for f in files):
        return None
    if recorded.get("size_bytes") != bag_size(bag) or recorded.get("sha256") != bag_sha256(bag):
        return None
    return s

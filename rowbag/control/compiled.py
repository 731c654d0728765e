"""The NMPC's NLP functions compiled to C once per machine and cached (casadi code generation).

casadi evaluates the NLP's functions (objective, constraints, their derivatives) in its virtual
machine; the same functions generated as C and compiled take about half the solve time
(benchmarks/replay.py, docs/performance.md), with bit-identical results (same operations in the
same order, no fast-math). Compiling one NLP takes ~10-15 s of CPU, so it is done once per
machine, in the background (a niced compiler process that outlives rowbag), into the user's cache
directory (``$ROWBAG_CACHE_DIR``, else ``$XDG_CACHE_HOME/rowbag``, else ``~/.cache/rowbag``; under
``nmpc/``); until the library is there the NLP runs interpreted. A library is keyed by everything
its code depends on: the casadi version, the solver plugin, the obstacle slots, every NMPC
configuration value and the source of the modules that formulate the OCP. Without a C compiler
or a writable cache directory the NLP stays interpreted, with one warning per process.
``ROWBAG_CACHE_DIR=none`` turns the cache off (the test suite sets it).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

import casadi as ca

from rowbag.config import NmpcConfig
from rowbag.io.warn import WarningCounter

log = logging.getLogger("rowbag")
CFLAGS = ("-O1", "-shared", "-fPIC")  # -O1: most of -O2's speed at half its compile time
LOCK_STALE_S = 600.0  # a lock older than this belongs to a compile that died
warnings = WarningCounter()  # per process: "compile:..." warnings (not in any report: machine facts)

_SOURCES = ("ocp.py", "objective.py", "unicycle.py")  # the modules whose code defines the NLP


def cache_dir() -> Path:
    """Where compiled NLPs are kept."""
    root = os.environ.get("ROWBAG_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "rowbag")
    return Path(root) / "nmpc"


def compiler() -> str | None:
    """The C compiler to use ($CC, else cc / gcc / clang on PATH), None when there is none."""
    for name in (os.environ.get("CC", ""), "cc", "gcc", "clang"):
        if name and shutil.which(name.split()[0]):
            return name
    return None


def nlp_key(cfg: NmpcConfig, per_step: int, plugin: str) -> str:
    """Hash of everything the generated code of one NLP depends on."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    parts = [ca.__version__, plugin, str(per_step), json.dumps(dataclasses.asdict(cfg), sort_keys=True), " ".join(CFLAGS)]
    for text in parts:
        h.update(text.encode())
        h.update(b"\0")
    for name in _SOURCES:
        h.update((here / name).read_bytes())
    return h.hexdigest()[:32]


class CompiledNlps:
    """Swaps built NLPs (rowbag.control.ocp.Problem) for their compiled twins once these exist.

    ``mode``: "off" (always interpreted), "cached" (use a library already in the cache), "on"
    (also start compiling the missing ones in the background)."""

    def __init__(self, cfg: NmpcConfig, mode: str = "off") -> None:
        self.cfg = cfg
        self.mode = "off" if os.environ.get("ROWBAG_CACHE_DIR") == "none" else mode  # no cache at all (test suites)
        self._pending: dict[str, Any] = {}  # key -> Problem still interpreted, its library on the way
        self._queued: list[tuple[str, Any]] = []  # compiled one at a time (~10-15 s of one CPU each)
        self._next_poll = 0.0

    def prebuilt(self, per_step: int, plugin: str, build: Callable[[str], Any]) -> Any | None:
        """``build(library)`` for the NLP's cached library (no symbolic build: at start-up that
        is most of the NMPC's time), None when the cache has none or it does not load."""
        if self.mode == "off":
            return None
        return self._open(nlp_key(dataclasses.replace(self.cfg, solver=plugin), per_step, plugin), build)

    def _open(self, key: str, make: Callable[[str], Any]) -> Any | None:
        """``make(path)`` of the cached library ``key``; None when there is none or it does not
        load (e.g. truncated by a full disk: the NLP stays interpreted, with a warning)."""
        lib = cache_dir() / f"{key}.so"
        if not lib.exists():
            return None
        try:
            return make(str(lib))
        except RuntimeError as exc:
            warnings.warn("compile:load", f"NMPC: cannot load the compiled NLP {lib} ({exc}); interpreted".splitlines()[0])
            return None

    def attach(self, problem: Any, per_step: int, plugin: str) -> None:
        """Use the cached library for ``problem`` (built by ocp.build) if there is one, else
        (mode "on") start compiling it; the swap then happens in ``poll``."""
        if self.mode == "off":
            return
        key = nlp_key(dataclasses.replace(self.cfg, solver=plugin), per_step, plugin)
        if self._load(problem, key):
            return
        if self.mode == "on":
            self._queued.append((key, problem))
            self._next()

    def _next(self) -> None:
        """Start the next queued compile unless one is running."""
        while self._queued and not self._pending:
            key, problem = self._queued.pop(0)
            if self._start(problem, key):
                self._pending[key] = problem

    def poll(self) -> None:
        """Swap in the libraries that finished compiling (checked at most once a second)."""
        if not self._pending or time.monotonic() < self._next_poll:
            return
        self._next_poll = time.monotonic() + 1.0
        for key in [k for k, p in self._pending.items() if self._load(p, k) or not (cache_dir() / f"{k}.lock").exists()]:
            del self._pending[key]  # swapped in, or the compile failed (lock gone, no library): interpreted
        self._next()

    def wait(self, timeout: float = 120.0) -> bool:
        """Block until every pending library is compiled and swapped in (benchmarks, tests)."""
        end = time.monotonic() + timeout
        while (self._pending or self._queued) and time.monotonic() < end:
            time.sleep(0.2)
            self._next_poll = 0.0
            self.poll()
        return not (self._pending or self._queued)

    def _load(self, problem: Any, key: str) -> bool:
        solver = self._open(key, lambda lib: ca.nlpsol(problem.solver.name(), problem.plugin, lib, problem.options))
        if solver is None:
            return False
        problem.solver = solver
        return True

    def _start(self, problem: Any, key: str) -> bool:
        cc = compiler()
        if cc is None:
            warnings.warn("compile:no-compiler", "NMPC: no C compiler (cc, gcc, clang or $CC): the NLP runs "
                          "interpreted, about half as fast")
            return False
        d = cache_dir()
        lock = d / f"{key}.lock"
        try:
            d.mkdir(parents=True, exist_ok=True)
            if lock.exists() and time.time() - lock.stat().st_mtime < LOCK_STALE_S:
                return True  # another process compiles it
            lock.write_text(str(os.getpid()))
        except OSError as exc:
            warnings.warn("compile:cache", f"NMPC: cannot write the compiled-NLP cache {d} ({exc}); interpreted".splitlines()[0])
            return False
        cmd = [sys.executable, "-m", "rowbag.control.compiled", str(d), key, problem.plugin, str(problem.per_step), cc,
               json.dumps(dataclasses.asdict(self.cfg))]
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(Path(__file__).resolve().parents[2]),
                                                                      os.environ.get("PYTHONPATH", "")) if p))
        subprocess.Popen(["nice", "-n", "19", *cmd] if shutil.which("nice") else cmd, cwd=d, env=env,
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)  # outlives rowbag; Ctrl-C in rowbag does not abort it
        log.info("NMPC: compiling an NLP into %s in the background", d)
        return True


def compile_nlp(d: Path, key: str, plugin: str, per_step: int, cc: str, cfg: NmpcConfig) -> None:
    """Build the NLP, generate its C code in ``d`` (the working directory: casadi writes there),
    compile it to a temporary name and rename it to ``KEY.so`` (atomic: a reader never sees half a
    library); the lock is removed either way."""
    from rowbag.control.ocp import build

    stem = f"nmpc_{key}_{os.getpid()}"
    try:
        problem = build(dataclasses.replace(cfg, solver=plugin), per_step)
        problem.solver.generate_dependencies(f"{stem}.c", {"with_header": False})
        subprocess.run([*shlex.split(cc), *CFLAGS, f"{stem}.c", "-o", f"{stem}.so"], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.replace(f"{stem}.so", d / f"{key}.so")
    finally:
        for leftover in (f"{stem}.c", f"{stem}.so", d / f"{key}.lock"):
            with contextlib.suppress(OSError):
                os.remove(leftover)


if __name__ == "__main__":  # the background compile started by CompiledNlps._start
    _d, _key, _plugin, _per_step, _cc, _cfg = sys.argv[1:7]
    compile_nlp(Path(_d), _key, _plugin, int(_per_step), _cc, NmpcConfig(**json.loads(_cfg)))

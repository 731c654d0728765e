"""Pipelined replay input: worker processes read MCAP chunks ahead of the navigator.

Per chunk, a worker process (started by ``forkserver``, else ``spawn``: never a fork of the
main process, which runs casadi and OpenCV threads) seeks, CRC-checks, decompresses and
deserialises the planned messages with its own file handle, decodes them to rowbag values
exactly as the serial replay does, and runs the stateless part of row detection on each
PointCloud2 (``RowDetector.reduce_cloud``: scale, transform, voxels, crop, outliers), so that a
few kB of voxels cross the process boundary instead of a 4 MB cloud. The main process keeps
every frame-to-frame state (TF tree, row state, NMPC, mission, outputs).

Order: results are merged with ``rowbag.io.reader.merge_chunks`` over the same ``ChunkPlan``
as ``Bag.messages``, at most ``per_worker`` chunks requested ahead per worker (memory does not
grow with the bag). Warnings raised in a worker travel with the chunk or message they belong to
and are counted in the main bag's ``WarningCounter`` where the serial replay counts them;
errors cross the boundary as the same ``RowbagError``; a dead worker is a ``ProcessingError``.
Workers ignore Ctrl-C: the main process stops them.

The sensor → base_link transform of a cloud needs the TF history *before* it, which a worker
sees only within its chunk: the worker reduces with the transform looked up in the static
transforms plus the chunk's own ``/tf`` messages up to the cloud, and the main process compares
it with its own lookup. When they differ (e.g. the latest odom → base_link sample is in the
previous chunk) the main process re-reads that cloud and detects it itself: the outputs are
byte-identical to the serial replay either way; only the speed-up is lost for that frame.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import multiprocessing
import multiprocessing.connection
import os
import resource
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

import numpy as np

from rowbag.config import Config
from rowbag.errors import ProcessingError, RowbagError
from rowbag.io.reader import ChunkPlan, McapBag, merge_chunks, open_bag
from rowbag.io.roles import Roles
from rowbag.io.tf import TfTree, sensor_to_base
from rowbag.perceive.rows import ReducedCloud, RowDetector
from rowbag.role_messages import decode_role_message, malformed_warning, scaled
from rowbag.types import Cloud, Transform

Warning_ = tuple[str, str]  # (key, message) of WarningCounter.warn
log = logging.getLogger("rowbag")


@dataclass(frozen=True)
class PrefetchSpec:
    """What every worker needs (pickled once per worker)."""

    path: str
    cfg: Config
    roles: Roles
    plan: ChunkPlan
    static_tf: tuple[Transform, ...]  # the bag's /tf_static, loaded by the main process


@dataclass
class PrefetchedCloud:
    """A PointCloud2 frame whose steps 1-6 a worker did (instead of the Cloud itself)."""

    stamp: float
    frame_id: str
    reduced: ReducedCloud | None  # None: the reduction raised; the main process redoes it and reports
    sensor_to_base: np.ndarray  # the transform the worker reduced with (checked by the main process)
    chunk_offset: int  # where the message is, to re-read it (ChunkIndex.chunk_start_offset,
    position: int  # index in McapBag.chunk_messages of that chunk)


@dataclass
class RoleMessage:
    """One planned message as the replay consumes it."""

    topic: str
    log_time: float  # s (epoch)
    value: Any  # rowbag value (rowbag.role_messages.decode_role_message), PrefetchedCloud for clouds
    ok: bool  # False: undecodable or malformed, skipped (its warnings say why)
    warnings: tuple[Warning_, ...] = ()


@dataclass
class ChunkResult:
    """What a worker returns for one chunk."""

    warnings: list[Warning_] = field(default_factory=list)  # chunk-level (damaged chunk)
    messages: list[tuple[int, RoleMessage]] = field(default_factory=list)  # (log time ns, message), file order
    cpu_s: float = 0.0  # worker CPU time spent on this chunk
    peak_rss_mb: float = 0.0  # the worker's peak resident memory so far


# ------------------------------------------------------------------------------------- worker


class ChunkWorker:
    """Reads, decodes and reduces whole chunks of one bag (one per worker process)."""

    def __init__(self, spec: PrefetchSpec, bag: McapBag | None = None) -> None:
        """``bag``: an open bag to read with (in the main process); else ``spec.path`` is opened."""
        self.spec = spec
        if bag is None:
            bag = open_bag(spec.path)  # type: ignore[assignment]
            if not isinstance(bag, McapBag) or not bag.indexed:
                bag.close()
                raise ProcessingError(f"{spec.path}: changed while being replayed (no longer an indexed MCAP)")
        self.bag = bag
        self.rows = RowDetector(spec.cfg.rows)
        self.chunks = {ci.chunk_start_offset: ci for ci in spec.plan.chunks}

    def read(self, chunk_offset: int) -> ChunkResult:
        cpu0 = time.process_time()
        out = ChunkResult()
        raw = self.bag.chunk_messages(self.chunks[chunk_offset], self.spec.plan, lambda k, m: out.warnings.append((k, m)))
        tf = self._static_tree()
        messages: list[Any] = [None] * len(raw)
        for j in sorted(range(len(raw)), key=lambda j: raw[j][0]):  # merge order within the chunk
            log_ns, (topic, _, data) = raw[j]
            messages[j] = (log_ns, self._message(topic, log_ns / 1e9, data, tf, chunk_offset, j))
        out.messages = messages
        out.cpu_s = time.process_time() - cpu0
        out.peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        return out

    def _static_tree(self) -> TfTree:
        tf = TfTree()
        for t in self.spec.static_tf:
            tf.add(t)
        return tf

    def _message(self, topic: str, now: float, data: Any, tf: TfTree, chunk_offset: int, position: int) -> RoleMessage:
        roles, warnings = self.spec.roles, []
        msg = self.bag.decode_or_warn(topic, data, lambda k, m: warnings.append((k, m)))
        if msg is None:
            return RoleMessage(topic, now, None, False, tuple(warnings))
        try:
            value = decode_role_message(roles, topic, self.bag.topics[topic].msgtype, msg, now)
        except ValueError as exc:
            return RoleMessage(topic, now, None, False, (*warnings, malformed_warning(topic, exc)))
        if topic == roles.tf:
            for tr in value:
                tf.add(tr)
        elif topic == roles.cloud:
            value = self._reduce(value, tf, chunk_offset, position)
        return RoleMessage(topic, now, value, True, tuple(warnings))

    def _reduce(self, cloud: Cloud, tf: TfTree, chunk_offset: int, position: int) -> PrefetchedCloud:
        cfg = self.spec.cfg
        s2b = sensor_to_base(tf, cloud.frame_id, cfg.frames, cloud.stamp)
        try:
            reduced: ReducedCloud | None = self.rows.reduce_cloud(scaled(cloud, cfg.frames.cloud_scale).xyz, s2b, rgb=cloud.rgb)
        except RowbagError:
            reduced = None
        return PrefetchedCloud(cloud.stamp, cloud.frame_id, reduced, s2b, chunk_offset, position)


def _as_rowbag_error(exc: BaseException) -> RowbagError:
    return exc if isinstance(exc, RowbagError) else ProcessingError(f"prefetch worker: {type(exc).__name__}: {exc}".splitlines()[0])


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc mallopt parameters


def _reuse_freed_memory() -> None:
    """glibc: serve the big buffers (4 MB chunks, clouds) from the heap and keep them after
    ``free``, instead of fresh zero-filled pages from the kernel for every chunk: the page
    faults cost ~20 % of a worker's CPU time. Memory stays bounded by the worker's peak use.
    A no-op where there is no glibc ``mallopt``."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    mallopt(_M_MMAP_THRESHOLD, 32 << 20)  # glibc's maximum
    mallopt(_M_TRIM_THRESHOLD, 256 << 20)


def _lower_priority(increment: int) -> None:
    """Add ``increment`` to this process's niceness (where the OS has ``nice``)."""
    if increment > 0 and hasattr(os, "nice"):
        try:
            os.nice(increment)
        except OSError:
            pass  # not permitted: run at the inherited priority


def _worker_main(spec: PrefetchSpec, conn: Any) -> None:
    """A worker process: answers each chunk offset received with ("ok", ChunkResult) or
    ("error", RowbagError); ends at None or when the main process is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle
    _reuse_freed_memory()
    _lower_priority(spec.cfg.replay.worker_nice)
    try:
        worker: ChunkWorker | None = ChunkWorker(spec)
        failure: RowbagError | None = None
    except Exception as exc:  # noqa: BLE001 - reported for every chunk, as a one-line error
        worker, failure = None, _as_rowbag_error(exc)
    conn.send(("ready", time.process_time()))
    while True:
        try:
            offset = conn.recv()
        except (EOFError, OSError):
            return
        if offset is None:
            return
        try:
            reply: tuple[str, Any] = ("ok", worker.read(offset)) if worker is not None else ("error", failure)
        except Exception as exc:  # noqa: BLE001 - crosses the process boundary as a RowbagError
            reply = ("error", _as_rowbag_error(exc))
        try:
            conn.send(reply)
        except OSError:
            return


# ---------------------------------------------------------------------------------------- main


class ChunkPrefetcher:
    """Worker processes (``ChunkWorker``) and the ordered merge of their results.

    Chunks are handed out in plan order to the workers that are ready, at most ``per_worker``
    ahead each, over one socket pair per worker (no executor threads in the main process to
    contend for the GIL). The workers start in a helper thread; with ``local_bag`` (the main
    process's open bag) every chunk no worker has been given yet, while they boot, and every
    chunk of a worker that died, is read by a ``ChunkWorker`` in the main process instead: the
    same code, so the same messages. ``messages(warn)`` yields the plan's messages in the
    serial order; use as a context manager (or ``close()``).
    """

    def __init__(self, spec: PrefetchSpec, workers: int = 2, per_worker: int = 3, local_bag: McapBag | None = None) -> None:
        self.spec = spec
        n = max(1, workers)
        self.per_worker = max(1, per_worker)
        self._local_bag = local_bag
        self._local: ChunkWorker | None = None
        ctx = _context()
        self._conns: list[Any] = []
        self._procs: list[Any] = []
        children = []
        for i in range(n):
            mine, theirs = ctx.Pipe(duplex=True)  # a socket pair: ~200 kB of buffer, results rarely block
            self._conns.append(mine)
            self._procs.append(ctx.Process(target=_worker_main, args=(spec, theirs), name=f"rowbag-prefetch-{i}", daemon=True))
            children.append(theirs)
        self._start_error: BaseException | None = None
        self._starter = threading.Thread(target=self._start, args=(children,), name="rowbag-prefetch-start", daemon=True)
        self._starter.start()
        self._state = ["starting"] * n  # "starting" | "ready" | "dead"
        self._outstanding = [0] * n
        self._assigned: deque[tuple[int, int]] = deque()  # (plan position, worker), plan order
        self._next = 0  # plan position of the next chunk nobody has been given
        self._consumed = 0
        self.startup_cpu_s = 0.0  # worker CPU time before their first chunk (after the fork)
        self.chunk_cpu_s = 0.0  # worker CPU time spent on the chunks consumed so far
        self.peak_rss_mb = 0.0  # largest peak RSS a worker reported
        self.chunks_read_in_main = 0

    def _start(self, children: list[Any]) -> None:
        try:
            with _sigint_blocked():  # inherited by the processes started here
                for proc, theirs in zip(self._procs, children):
                    proc.start()
                    theirs.close()  # the worker holds the only copy: EOF here when it dies
        except BaseException as exc:  # noqa: BLE001 - reported when a chunk needs the workers
            self._start_error = exc

    def messages(self, warn: Callable[[str, str], None]) -> Iterator[RoleMessage]:
        """Every planned message (skipped ones included, ``ok=False``), chunk warnings passed to ``warn``."""

        def load(ci: Any) -> list[tuple[int, RoleMessage]]:
            result = self._read(ci.chunk_start_offset)
            for key, message in result.warnings:
                warn(key, message)
            return result.messages

        yield from merge_chunks(self.spec.plan.chunks, load, topic_of=lambda m: m.topic)

    def _read(self, chunk_offset: int) -> ChunkResult:
        chunks, k = self.spec.plan.chunks, self._consumed
        if chunks[k].chunk_start_offset != chunk_offset:  # merge_chunks loads in plan order
            raise ProcessingError(f"prefetch out of order: chunk at byte {chunk_offset} requested, "
                                  f"{chunks[k].chunk_start_offset} next")
        self._consumed += 1
        self._hand_out()
        while not (self._assigned and self._assigned[0][0] == k):  # no worker has it (yet)
            if self._local_bag is not None:
                self._next = max(self._next, k + 1)
                return self._read_here(chunk_offset)
            self._wait_for_a_worker()
            self._hand_out()
        _, worker = self._assigned.popleft()
        self._outstanding[worker] -= 1
        reply = self._recv(worker) if self._state[worker] == "ready" else None
        if reply is None:  # the worker died: read here
            return self._read_here(chunk_offset)
        kind, value = reply
        if kind == "error":
            raise value
        self.chunk_cpu_s += value.cpu_s
        self.peak_rss_mb = max(self.peak_rss_mb, value.peak_rss_mb)
        return value

    def _hand_out(self) -> None:
        """Give the next chunks to the ready workers (in plan order), up to ``per_worker`` each."""
        self._poll_ready()
        chunks = self.spec.plan.chunks
        while self._next < len(chunks):
            ready = [w for w, s in enumerate(self._state) if s == "ready" and self._outstanding[w] < self.per_worker]
            if not ready:
                return
            worker = min(ready, key=lambda w: self._outstanding[w])
            try:
                self._conns[worker].send(chunks[self._next].chunk_start_offset)
            except OSError:
                self._lost(worker)
                continue
            self._assigned.append((self._next, worker))
            self._outstanding[worker] += 1
            self._next += 1

    def _poll_ready(self) -> None:
        """Note the workers that have started (non-blocking)."""
        if self._starter.is_alive():
            return
        for w, conn in enumerate(self._conns):
            if self._state[w] != "starting":
                continue
            if self._start_error is not None:
                self._lost(w)
                continue
            try:
                if conn.poll():
                    self.startup_cpu_s += conn.recv()[1]
                    self._state[w] = "ready"
            except (EOFError, OSError):
                self._lost(w)

    def _wait_for_a_worker(self) -> None:
        """Without a local reader: block until a worker has started; raise when none can."""
        self._starter.join()
        self._poll_ready()
        if all(s == "dead" for s in self._state):
            raise self._failure()
        starting = [w for w, s in enumerate(self._state) if s == "starting"]
        if starting and "ready" not in self._state:
            multiprocessing.connection.wait([self._conns[w] for w in starting])

    def _recv(self, worker: int) -> tuple[str, Any] | None:
        try:
            return self._conns[worker].recv()
        except (EOFError, OSError):
            self._lost(worker)
            if self._local_bag is None:
                raise self._failure() from None
            return None

    def _read_here(self, chunk_offset: int) -> ChunkResult:
        if self._local_bag is None:
            raise self._failure()
        if self._local is None:
            self._local = ChunkWorker(self.spec, self._local_bag)
        self.chunks_read_in_main += 1
        return self._local.read(chunk_offset)

    def _lost(self, worker: int) -> None:
        if self._state[worker] == "dead":
            return
        self._state[worker] = "dead"
        proc = self._procs[worker]
        if proc.pid is not None:
            proc.join(timeout=1)
        if self._local_bag is not None:
            log.warning("rowbag: warning: prefetch worker %d stopped (exit code %s); reading its chunks in the main "
                        "process", worker, proc.exitcode)

    def _failure(self) -> ProcessingError:
        why = f"could not start ({self._start_error})" if self._start_error else \
            f"died (exit code {', '.join(str(p.exitcode) for p in self._procs)})"
        return ProcessingError(f"{self.spec.path}: the prefetch workers {why}; a script calling replay_bag needs an "
                               "`if __name__ == '__main__':` guard, or set replay.pipeline: off".splitlines()[0])

    def close(self, wait: bool = True) -> None:
        """Stop the workers: asked to finish (``wait``), else (after an error or Ctrl-C) terminated."""
        self._starter.join()
        if wait:
            for conn in self._conns:
                try:
                    conn.send(None)
                except OSError:
                    pass
        for proc in self._procs:
            if proc.pid is None:  # never started
                continue
            if wait:
                proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=5)
        for conn in self._conns:
            conn.close()

    def __enter__(self) -> ChunkPrefetcher:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close(wait=exc_type is None)


def _context() -> Any:
    """'forkserver' (POSIX): workers fork from a clean server process that imported this module
    once, instead of each importing numpy, OpenCV, rosbags, ... again; 'spawn' elsewhere."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([__name__, "rowbag.io.decode"])
    return ctx


@contextlib.contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in this (helper) thread meanwhile: the processes it starts inherit the
    mask, so a Ctrl-C, even one while a worker still imports, is the main thread's alone."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def reread_cloud(bag: McapBag, plan: ChunkPlan, item: PrefetchedCloud) -> Any:
    """The ROS message of a prefetched cloud, read again by the main process."""
    failures: list[Warning_] = []
    record = lambda key, message: failures.append((key, message))  # noqa: E731
    chunk = next(ci for ci in plan.chunks if ci.chunk_start_offset == item.chunk_offset)
    raw = bag.chunk_messages(chunk, plan, record)
    msg = None
    if item.position < len(raw):
        topic, _, data = raw[item.position][1]
        msg = bag.decode_or_warn(topic, data, record)
    if msg is None:
        reason = failures[0][1] if failures else "message missing"
        raise ProcessingError(f"{bag.path}: a cloud read by a prefetch worker cannot be read again ({reason})")
    return msg

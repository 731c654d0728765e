"""Run one task per bag on this machine's processes (``local``) or on a Ray cluster (``ray``).

``local``: a single bag runs in this process (its own per-frame progress bar, Ctrl-C at frame
boundaries); several run in a process pool (``--jobs``). ``ray``: one Ray Core task per bag,
reserving ``executor.cpus_per_bag`` CPUs and a memory estimated from the bag's size, with
``executor.max_retries`` re-runs when the worker process dies; Ray is imported only here, only
then. Either way a bag's failure is its own ``failed`` row (rowbag.fleet.tasks), results are
written by the worker through a staging directory (rowbag.fleet.atomic), Ctrl-C cancels what
is outstanding and removes staging directories, and rows come back in the jobs' order.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rowbag.config import ExecutorConfig
from rowbag.errors import InputError
from rowbag.fleet.atomic import remove_stale
from rowbag.fleet.tasks import BagJob, run_bag_job

Row = dict[str, Any]
OnDone = Callable[[BagJob, Row], None]
RAY_MISSING = "--executor ray needs Ray, which is not installed: pip install 'rowbag[ray]'"


@dataclass(frozen=True)
class ExecutorSettings:
    """The executor of one run: the config section with the command line's overrides."""

    kind: str = "local"
    ray_address: str = ""
    max_retries: int = 2
    cpus_per_bag: float = 1.0
    memory_base_mb: float = 512.0
    memory_per_gb_mb: float = 128.0
    jobs: int = 0  # local: processes (0 = CPU count); ray without an address: CPUs of the local instance

    @classmethod
    def from_config(cls, ex: ExecutorConfig, *, kind: str | None = None, ray_address: str | None = None,
                    jobs: int = 0) -> ExecutorSettings:
        kind = kind or ex.kind
        if kind not in ("local", "ray"):
            raise InputError(f"--executor must be local or ray, got '{kind}'")
        if ray_address and kind != "ray":
            raise InputError("--ray-address needs --executor ray")
        address = ex.ray_address if ray_address is None else ray_address
        return cls(kind, address, ex.max_retries, ex.cpus_per_bag, ex.memory_base_mb, ex.memory_per_gb_mb, jobs)

    def memory_bytes(self, size_bytes: int) -> int:
        """Memory reserved for a bag task: base + per GB of bag."""
        return int((self.memory_base_mb + self.memory_per_gb_mb * size_bytes / 1e9) * 1e6)


def run_jobs(jobs: list[BagJob], settings: ExecutorSettings, on_done: OnDone | None = None,
             fn: Callable[[BagJob], Row] = run_bag_job) -> list[Row]:
    """Every job's row (see ``run_bag_job``) plus ``attempts`` and ``executor``, in job order;
    ``on_done(job, row)`` as each finishes (in completion order)."""
    if not jobs:
        return []
    try:
        if settings.kind == "ray":
            rows = _run_ray(jobs, settings, on_done, fn)
        else:
            rows = _run_local(jobs, settings, on_done, fn)
    finally:  # staging directories of killed or interrupted workers: never mistaken for results
        for job in jobs:
            if job.kind == "replay":
                remove_stale(Path(job.out))
    return [rows[i] for i in range(len(jobs))]


def _finish(rows: dict[int, Row], i: int, job: BagJob, row: Row, attempts: int | None, kind: str,
            on_done: OnDone | None) -> None:
    row.update(attempts=attempts, executor=kind)
    rows[i] = row
    if on_done:
        on_done(job, row)


def _died(job: BagJob, attempts: int, detail: str) -> Row:
    return {"name": job.name, "path": job.path, "output": job.out, "status": "failed",
            "error": f"worker died {attempts} times ({detail})", "exit_code": 1,
            "summary": None, "evaluation": None, "duration_s": None, "worker_peak_rss_mb": None, "host": None}


# ------------------------------------------------------------------------------------- local
def _run_local(jobs: list[BagJob], s: ExecutorSettings, on_done: OnDone | None,
               fn: Callable[[BagJob], Row]) -> dict[int, Row]:
    rows: dict[int, Row] = {}
    if len(jobs) == 1:
        _finish(rows, 0, jobs[0], fn(jobs[0]), 1, "local", on_done)
        return rows
    workers = max(1, min(len(jobs), s.jobs or os.cpu_count() or 1))
    attempts = [0] * len(jobs)
    todo = list(range(len(jobs)))
    while todo:  # a pool whose worker died is broken: a new one takes the unfinished bags
        queue = list(todo)
        with ProcessPoolExecutor(max_workers=workers, initializer=_pool_worker_init) as pool:
            running: dict[Future[Row], int] = {}
            try:
                while queue or running:
                    while queue and len(running) < workers:  # only bags that start are charged an attempt
                        i = queue.pop(0)
                        attempts[i] += 1
                        running[pool.submit(_pool_call, fn, jobs[i])] = i
                    done, _ = wait(running, return_when=FIRST_COMPLETED)
                    broken = False
                    for fut in done:
                        i = running.pop(fut)
                        try:
                            _finish(rows, i, jobs[i], fut.result(), attempts[i], "local", on_done)
                        except BrokenProcessPool:
                            broken = True
                    if broken:
                        break
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)  # workers stop at a frame boundary on Ctrl-C
                raise
        todo = [i for i in todo if i not in rows]
        for i in [i for i in todo if attempts[i] > s.max_retries]:
            _finish(rows, i, jobs[i], _died(jobs[i], attempts[i], "process pool broken"), attempts[i], "local", on_done)
        todo = [i for i in todo if i not in rows]
    return rows


def _pool_worker_init() -> None:
    signal.signal(signal.SIGINT, _idle_sigint)


def _idle_sigint(signum: int, frame: Any) -> None:
    raise SystemExit(130)  # Ctrl-C reaching an idle pool worker: end quietly (no traceback)


def _pool_call(fn: Callable[[BagJob], Row], job: BagJob) -> Row:
    """``fn(job)`` with Python's Ctrl-C handling (the replay defers it to a frame boundary)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return fn(job)
    finally:
        signal.signal(signal.SIGINT, previous)


# --------------------------------------------------------------------------------------- ray
def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise InputError(RAY_MISSING) from None
    return ray


def _start_ray(ray: Any, s: ExecutorSettings) -> bool:
    """Connect to the cluster (or start a local instance); True when this run started it."""
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                              "logging_level": logging.WARNING, "configure_logging": True}
    if s.ray_address:
        _check_reachable(s.ray_address)
        kwargs["address"] = s.ray_address
    elif s.jobs:
        kwargs["num_cpus"] = s.jobs
    try:
        with _sigint_blocked():
            ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"the Ray cluster at {s.ray_address}" if s.ray_address else "a local Ray instance"
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise InputError(f"cannot start or join {where}: {reason}") from None
    return True


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """A clear error at once for a HOST:PORT nobody listens on (Ray itself retries for minutes)."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto" and other forms Ray resolves itself
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise InputError(f"cannot reach the Ray cluster at {address}: {exc.strerror or exc} "
                         "(is 'ray start --head' running there?)") from None


@contextmanager
def executor_session(settings: ExecutorSettings) -> Iterator[None]:
    """Keep one Ray connection (or local instance) over several ``run_jobs`` calls of a command;
    a no-op for the local executor."""
    if settings.kind != "ray":
        yield
        return
    ray = import_ray()
    started = _start_ray(ray, settings)
    try:
        yield
    finally:
        if started:
            ray.shutdown()


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT blocked while the local instance starts: its daemons inherit the mask, so a
    terminal's Ctrl-C (sent to the whole process group) reaches only rowbag, which receives a
    Ctrl-C pressed meanwhile once it is unblocked."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _largest_node_memory(ray: Any) -> float:
    mem = [n.get("Resources", {}).get("memory", 0.0) for n in ray.nodes() if n.get("Alive")]
    return max(mem) if mem else 0.0


def _run_ray(jobs: list[BagJob], s: ExecutorSettings, on_done: OnDone | None,
             fn: Callable[[BagJob], Row]) -> dict[int, Row]:
    ray = import_ray()
    started = _start_ray(ray, s)
    rows: dict[int, Row] = {}
    refs: dict[Any, int] = {}
    try:
        task = ray.remote(fn)
        node_mem = _largest_node_memory(ray)
        for i, job in enumerate(jobs):
            mem = s.memory_bytes(job.size_bytes)
            if node_mem:
                mem = min(mem, int(node_mem))  # never unschedulable
            ref = task.options(num_cpus=s.cpus_per_bag, memory=mem, max_retries=s.max_retries,
                               retry_exceptions=False, name=f"rowbag:{job.kind}:{job.name}").remote(job)
            refs[ref] = i
        pending = list(refs)
        while pending:
            # every finished one within a second (one wait per bag is quadratic in thousands of bags)
            done, pending = ray.wait(pending, num_returns=min(len(pending), 256), timeout=1.0)
            for ref in done:
                i = refs[ref]
                try:
                    row = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the worker (or its node) died on every attempt
                    row = _died(jobs[i], s.max_retries + 1, type(exc).__name__)
                _finish(rows, i, jobs[i], row, None, "ray", on_done)  # Ray does not tell the attempt
    except BaseException:
        _cancel(ray, [r for r, i in refs.items() if i not in rows])
        raise
    finally:
        if started:
            ray.shutdown()
    return rows


def _cancel(ray: Any, refs: list[Any]) -> None:
    """Cancel outstanding tasks: a running one gets a KeyboardInterrupt (its bag removes its
    staging directory); one still running after ``CANCEL_GRACE_S`` is killed."""
    left = _cancel_and_wait(ray, refs, force=False)
    if left:
        _cancel_and_wait(ray, left, force=True)


CANCEL_GRACE_S = 5.0


def _cancel_and_wait(ray: Any, refs: list[Any], force: bool) -> list[Any]:
    for ref in refs:
        try:
            ray.cancel(ref, force=force)
        except Exception:  # noqa: BLE001 - already finished or its node is gone
            pass
    deadline = time.monotonic() + CANCEL_GRACE_S
    left = refs
    while left and time.monotonic() < deadline:
        _, left = ray.wait(left, num_returns=len(left), timeout=0.2)
    return left

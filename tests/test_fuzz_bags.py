"""Fuzz: a few hundred deterministic damaged copies of a small MCAP bag (tests.mcap_mutants),
each read in-process as a replay reads it (open_bag, the message stream, the Replayer's frames
with a stub navigator). For every mutant: no exception other than InputError (exit 2), no hang,
and whatever differs from the intact bag's output comes with a counted warning."""

from __future__ import annotations

import hashlib
import signal
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rowbag.config import Config
from rowbag.errors import InputError
from rowbag.io import messages as M
from rowbag.io.reader import open_bag
from rowbag.replay import Replayer
from rowbag.types import Pose2D
from tests.bags import T0, camera_tf, write_mcap
from tests.mcap_mutants import mutants

PER_MUTANT_S = 10  # a mutant taking longer is a hang


def small_bag(path: Path, n: int = 12) -> Path:
    """12 frames 0.1 s apart: clouds, odometry, cmd_vel (some at the cloud's log time), tf_static; ~8 chunks."""
    rng = np.random.default_rng(5)
    msgs = [("/tf_static", M.TF_MESSAGE, M.tf_message(camera_tf(T0)), T0)]
    for i in range(n):
        t = T0 + 0.1 * i
        xyz = rng.uniform(0.5, 4.0, (60, 3)).astype(np.float32)
        msgs += [("/points", M.POINTCLOUD2, M.point_cloud2(t, "camera_color_optical_frame", xyz), t + 0.01),
                 ("/odom", M.ODOMETRY, M.odometry(t, "odom", "base_link", Pose2D(0.04 * i, 0, 0), 0.4, 0.0), t + 0.01),
                 ("/cmd_vel", M.TWIST, M.twist(0.4, 0.01 * i), t + 0.02)]
    return write_mcap(path, sorted(msgs, key=lambda m: m[3]), chunk_size=2500)


class StubNavigator:
    """Records what the replay hands to the navigator (no row detection, no NMPC)."""

    warnings: dict = {}

    def on_odometry(self, odom): self.pose = odom.pose  # noqa: E704
    def on_start(self, t): pass  # noqa: E704
    def on_cancel(self, t): pass  # noqa: E704
    def on_rgbd(self, *a): return []  # noqa: E704

    def on_cloud(self, cloud, s2b):
        return (cloud.stamp, cloud.frame_id, len(cloud.xyz),
                                                  hashlib.sha1(np.ascontiguousarray(cloud.xyz).tobytes()).hexdigest(),
                tuple(np.round(s2b, 6).ravel()))


def output(path: Path, reference: tuple | None = None) -> tuple[tuple, bool]:
    """(what a replay of ``path`` is made of, whether anything was warned); InputError propagates.
    The frames are a function of the bag's topics, start time and message stream: when these
    equal ``reference``'s, so do its frames (not replayed again, which halves the test's time)."""
    with open_bag(path) as bag:
        meta = (bag.format, bag.start_time, tuple((t.name, t.msgtype, t.count, t.known) for t in bag.topics.values()))
        stream = tuple((m.topic, m.log_time, hashlib.sha1(bytes(m.msg)).hexdigest()) for m in bag.messages(decode=False))
        if reference is not None and (meta, stream) == reference[:2]:
            return reference, bool(bag.warnings)
        nav = StubNavigator()
        rep = Replayer(bag, Config(), navigator=nav, pipeline=False)
        frames = []
        for fr in rep.frames():
            frames.append((fr.log_time, fr.result, fr.rec_cmd, fr.odom_twist))
        return (meta, stream, tuple(frames)), bool(bag.warnings)


class _Hang(Exception):
    pass


def _alarm(signum, frame):
    raise _Hang


@pytest.fixture(scope="module")
def intact(tmp_path_factory):
    path = small_bag(tmp_path_factory.mktemp("fuzz") / "small.mcap")
    out, warned = output(path)
    assert not warned and len(out[2]) == 12
    return path, out


def read_mutants(named: Iterable[tuple[str, bytes]], path: Path, read: Callable[[Path], Any]) -> Iterator[tuple[str, str, Any]]:
    """Each (name, bytes) written to ``path`` and read with ``read(path)`` under a per-mutant
    alarm: (name, outcome, value) with outcome "exit 2" (InputError), "crash" (value: the hang
    or the error a user would see as a traceback) or "ok" (value: what ``read`` returned)."""
    previous = signal.signal(signal.SIGALRM, _alarm)
    try:
        for name, blob in named:
            path.write_bytes(blob)
            outcome, value = "ok", None
            signal.alarm(PER_MUTANT_S)
            try:
                value = read(path)
            except InputError:
                outcome = "exit 2"
            except _Hang:
                outcome, value = "crash", "hang"
            except Exception as exc:  # noqa: BLE001 - a traceback in the CLI
                outcome, value = "crash", f"{type(exc).__name__}: {exc}"
            finally:
                signal.alarm(0)
            yield name, outcome, value
    finally:
        signal.signal(signal.SIGALRM, previous)


def test_every_damaged_copy_is_an_input_error_or_warned_when_it_differs(intact, tmp_path):
    path, reference = intact
    tally: Counter = Counter()
    silent, crashed = [], []
    for name, outcome, value in read_mutants(mutants(path.read_bytes(), seed=16), tmp_path / "m.mcap",
                                             lambda p: output(p, reference)):
        if outcome == "exit 2":
            tally["exit 2"] += 1
        elif outcome == "crash":
            crashed.append((name, value))
        else:
            out, warned = value
            same = out == reference
            tally["exit 0, same"] += same
            tally["exit 0, differs, warned"] += (not same) and warned
            tally["exit 0, warned"] += warned
            if not same and not warned:
                silent.append(name)
    total = sum(tally[k] for k in ("exit 2", "exit 0, same")) + tally["exit 0, differs, warned"] + len(silent) + len(crashed)
    print(f"\nfuzz: {total} mutants; {dict(tally)}; silent {len(silent)}; crashed {len(crashed)}")
    assert total >= 300
    assert not crashed, crashed[:5]
    assert not silent, silent[:10]

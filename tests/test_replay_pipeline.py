"""The pipelined replay (rowbag.replay_prefetch) against the serial one: byte-identical outputs,
the same counted warnings for damaged chunks and malformed messages, errors from a worker as
one-line RowbagErrors, and Ctrl-C that ends the run (and its workers) promptly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rowbag.config import Config
from rowbag.errors import InputError
from rowbag.io.reader import merge_chunks

T0 = 1.7e9
OUTPUTS = ("frames.csv", "events.jsonl", "replay.mcap")


def write_bag(path: Path, frames: int = 40, rate: float = 10.0, dynamic_sensor_tf: bool = False,
              late_odom: bool = False, chunk_size: int = 64 * 1024, points: int = 3000) -> Path:
    """A straight row 2.5 m wide, one chunk every cloud or two. ``/tf`` carries odom → base_link
    at 2x the cloud rate, logged just before each cloud, one sample stamped half a period before
    it and one at its stamp: the transform each cloud needs is in its own chunk.
    ``dynamic_sensor_tf``: base_link → lidar on ``/tf`` too (no /tf_static), moving a little, and
    both samples stamped *after* the cloud: its transform comes from the previous frame's
    samples, often in the previous chunk. ``late_odom``: odometry logged out of order, so that
    chunks overlap in log time."""
    from rowbag.io import messages as m
    from rowbag.io.mcap_writer import McapWriter
    from rowbag.types import Pose2D, Transform

    rng = np.random.default_rng(3)
    mount = lambda t, z: Transform("base_link", "lidar", (0.0, 0.0, z), (0, 0, 0, 1), t, False)  # noqa: E731
    with McapWriter(path, chunk_size=chunk_size) as w:
        if not dynamic_sensor_tf:
            w.write("/tf_static", m.TF_MESSAGE, m.tf_message([Transform("base_link", "lidar", (0.0, 0.0, 0.5), (0, 0, 0, 1), T0, True)]), T0)
        for i in range(frames):
            t = T0 + i / rate
            for k in (0, 1):
                ts = t + (0.3 + 0.2 * k if dynamic_sensor_tf else k - 1) * 0.5 / rate
                odom_tf = Transform("odom", "base_link", (0.4 * (ts - T0), 0.01 * i, 0.0), (0, 0, 0.01 * i, 1.0), ts, False)
                tfs = [odom_tf] + ([mount(ts, 0.5 + 0.001 * (i % 3))] if dynamic_sensor_tf else [])
                w.write("/tf", m.TF_MESSAGE, m.tf_message(tfs), t - 0.01 + 0.004 * k)
            x = rng.uniform(0.3, 6.0, points)
            side = np.where(rng.random(points) < 0.5, 1.0, -1.0)
            y = side * 1.25 - 0.2 + rng.normal(0.0, 0.08, points)
            z = rng.uniform(-0.2, 1.2, points)
            w.write("/points", m.POINTCLOUD2, m.point_cloud2(t, "lidar", np.column_stack([x, y, z]).astype(np.float32)), t)
            odom_log = t - 0.15 if late_odom and i % 4 == 3 else t + 0.001
            w.write("/odom", m.ODOMETRY, m.odometry(t, "odom", "base_link", Pose2D(0.4 * i / rate, 0.0, 0.0), 0.4, 0.0), odom_log)
            w.write("/cmd_vel", m.TWIST, m.twist(0.4, 0.0), t + 0.002)
    return path


def replay(bag: Path, out: Path, pipeline: bool) -> dict:
    from rowbag.replay import replay_bag

    return replay_bag(bag, out, Config(), timings=False, progress=False, pipeline=pipeline)


def assert_same_outputs(serial: Path, piped: Path, s_serial: dict, s_piped: dict) -> None:
    for name in OUTPUTS:
        assert (serial / name).read_bytes() == (piped / name).read_bytes(), name
    strip = lambda p: {k: v for k, v in json.loads((p / "summary.json").read_text()).items() if k != "timing"}  # noqa: E731
    assert strip(serial) == strip(piped)
    assert s_serial["timing"]["pipeline"]["workers"] == 0 and s_piped["timing"]["pipeline"]["workers"] == 2


@pytest.mark.parametrize("variant", [{}, {"dynamic_sensor_tf": True}, {"late_odom": True}], ids=["static", "dynamic_tf", "overlap"])
def test_pipelined_outputs_are_byte_identical_to_serial(tmp_path, variant):
    bag = write_bag(tmp_path / "row.mcap", **variant)
    s_serial = replay(bag, tmp_path / "serial", pipeline=False)
    s_piped = replay(bag, tmp_path / "piped", pipeline=True)
    assert s_serial["frames"] == 40 and s_serial["row_status"].get("ok", 0) > 30
    assert_same_outputs(tmp_path / "serial", tmp_path / "piped", s_serial, s_piped)
    redone = s_piped["timing"]["pipeline"]["clouds_redone_in_main"]
    if variant.get("dynamic_sensor_tf"):
        # the mount moves between chunks: some worker guesses are wrong and redone in the main
        # process, some right — both paths are exercised, and the outputs are still identical
        assert 0 < redone < 40
    else:
        assert redone == 0  # every worker guess was right


def test_overlapping_chunks_are_merged_in_log_time_order(tmp_path):
    from rowbag.io.reader import open_bag

    bag = write_bag(tmp_path / "overlap.mcap", frames=20, late_odom=True)
    with open_bag(bag) as b:
        plan = b.chunk_plan()
        overlaps = sum(a.message_end_time > c.message_start_time for a, c in zip(plan.chunks, plan.chunks[1:]))
        times = [bm.log_time for bm in b.messages()]
    assert overlaps > 0
    assert times == sorted(times)


def test_merge_chunks_orders_ties_by_file_position():
    class Ci:
        def __init__(self, start: int, offset: int, items: list[tuple[int, str]]) -> None:
            self.message_start_time, self.chunk_start_offset, self.items = start, offset, items

    a = Ci(0, 100, [(0, "a0"), (5, "a5"), (5, "a5b"), (9, "a9")])
    b = Ci(5, 200, [(5, "b5"), (6, "b6")])
    order: list[int] = []
    out = list(merge_chunks([b, a], lambda ci: order.append(ci.chunk_start_offset) or ci.items))
    assert out == ["a0", "a5", "a5b", "b5", "b6", "a9"]
    assert order == [100, 200]  # loaded in plan order (start time, offset)


def test_damaged_chunk_and_malformed_cloud_give_the_same_warnings(tmp_path):
    from rowbag.io.mcap_writer import McapWriter
    from rowbag.io.reader import open_bag

    good = write_bag(tmp_path / "good.mcap")
    malformed = tmp_path / "malformed.mcap"
    with open_bag(good) as src, McapWriter(malformed, chunk_size=64 * 1024) as w:
        clouds = 0
        for bm in src.messages():
            if bm.topic == "/points":
                clouds += 1
                if clouds == 9:
                    bm.msg.data = bm.msg.data[:10]  # truncated point data
            w.write(bm.topic, bm.msgtype, bm.msg, bm.log_time)
    with open_bag(malformed) as b:
        victim = b.chunk_plan().chunks[5]
    data = bytearray(malformed.read_bytes())
    data[victim.chunk_start_offset + victim.chunk_length // 2] ^= 0x01
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    s_serial = replay(bad, tmp_path / "serial", pipeline=False)
    s_piped = replay(bad, tmp_path / "piped", pipeline=True)
    assert s_serial["warnings"]["replay:/points"] == 1
    assert s_serial["warnings"]["corrupt"] == 1
    assert any(k.startswith("missing:") for k in s_serial["warnings"])
    assert_same_outputs(tmp_path / "serial", tmp_path / "piped", s_serial, s_piped)


def test_worker_errors_arrive_as_one_line_rowbag_errors(tmp_path):
    from rowbag.io.reader import open_bag
    from rowbag.io.roles import detect_roles
    from rowbag.replay_prefetch import ChunkPrefetcher, PrefetchSpec

    bag = write_bag(tmp_path / "row.mcap", frames=5)
    with open_bag(bag) as b:
        spec = PrefetchSpec(str(tmp_path / "gone.mcap"), Config(), detect_roles(b.topics, Config().topics), b.chunk_plan(), ())
    with ChunkPrefetcher(spec, workers=1) as pf, pytest.raises(InputError, match="no such file"):
        next(pf.messages(lambda k, m: None))


def test_auto_mode_keeps_small_bags_serial_and_off_switch(tmp_path):
    """auto: serial below replay.pipeline_min_mb or with too few idle CPUs."""
    from rowbag.io.reader import open_bag
    from rowbag.replay import Replayer

    bag = write_bag(tmp_path / "row.mcap", frames=5)
    with open_bag(bag) as b:
        with Replayer(b, Config()) as rep:
            assert not rep.pipelined  # far below replay.pipeline_min_mb
        with Replayer(b, Config().replace(replay={"pipeline": "off"}), pipeline=None) as rep:
            assert not rep.pipelined
        with Replayer(b, Config().replace(replay={"pipeline_min_mb": 0.0, "pipeline_min_idle_cpus": 0.0})) as rep:
            assert rep.pipelined
        with Replayer(b, Config().replace(replay={"pipeline_min_mb": 0.0, "pipeline_min_idle_cpus": 1000.0})) as rep:
            assert not rep.pipelined  # never that many idle CPUs: a busy machine replays serially
        with pytest.raises(InputError, match="auto, on or off"):
            Replayer(b, Config(), pipeline="sometimes")
        with Replayer(b, Config(), pipeline="on", debug=True) as rep:
            assert not rep.pipelined  # debug frames need the points: serial


def _descendants(pid: int) -> list[int]:
    """Child processes, theirs, ... (the forkserver's workers are its children, not ours)."""
    out = []
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            for child in (task / "children").read_text().split():
                out += [int(child), *_descendants(int(child))]
    except OSError:  # exited meanwhile
        pass
    return out


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs /proc")
def test_ctrl_c_stops_the_replay_and_its_workers(tmp_path):
    # many small frames: the replay lasts ~10 s (per-frame NMPC), well past the interrupt below
    bag = write_bag(tmp_path / "long.mcap", frames=3000, points=2000, chunk_size=256 * 1024)
    cfg = tmp_path / "on.yaml"
    cfg.write_text("replay:\n  pipeline: 'on'\n")
    proc = subprocess.Popen([sys.executable, "-m", "rowbag", "replay", str(bag), "-o", str(tmp_path / "out"), "-c", str(cfg)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            # as from a terminal: a test run started in the background (`cmd &`)
                            # passes SIGINT on ignored, and Python then installs no handler
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        while len(_descendants(proc.pid)) < 3 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        workers = _descendants(proc.pid)
        assert len(workers) >= 3, "prefetch workers did not start"  # 2 workers + the process they fork from
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    deadline = time.monotonic() + 10
    while any(Path(f"/proc/{w}").exists() for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(Path(f"/proc/{w}").exists() for w in workers)


@pytest.mark.parametrize("outlier_method", ["lattice", "open3d"])
def test_reduce_then_detect_reduced_equals_detect_frame_by_frame(outlier_method):
    """The split the pipeline relies on: steps 1-6 elsewhere, the stateful rest here, the same
    results and the same row state over a sequence (gaps make the state matter)."""
    from dataclasses import asdict

    from rowbag.config import RowsConfig
    from rowbag.perceive.rows import RowDetector
    from tests.synthetic_rows import vineyard, vlp16_cloud

    cfg = RowsConfig(outlier_method=outlier_method)
    whole, split = RowDetector(cfg), RowDetector(cfg)
    scenes = [vineyard(offset=0.2 * np.sin(i), left_gaps=((1.0, 4.0),) if i % 3 == 1 else ()) for i in range(6)]
    for i, scene in enumerate(scenes):
        xyz, t = vlp16_cloud(scene, azimuth_steps=900, seed=i)
        xyz = xyz.astype(np.float32)
        a = whole.detect(xyz, t, float(i), debug=True)
        b = split.detect_reduced(split.reduce_cloud(xyz, t, debug=True), t, float(i), debug=True)
        da, db = asdict(a), asdict(b)
        for d in (da, db):
            d["debug"].pop("step_ms")
        np.testing.assert_equal(da, db)
        assert whole.state == split.state
    assert split.reduce_cloud(np.zeros((0, 3), np.float32), t).n_input == 0
    with pytest.raises(InputError):
        split.reduce_cloud(np.zeros((5, 2), np.float32), t)


def test_time_window_is_the_same_on_both_paths(tmp_path):
    from rowbag.replay import replay_bag

    bag = write_bag(tmp_path / "row.mcap")
    s = {mode: replay_bag(bag, tmp_path / str(mode), Config(), start=1.05, end=3.0, timings=False, progress=False,
                          pipeline=mode) for mode in (False, True)}
    assert s[False]["frames"] == 19
    assert_same_outputs(tmp_path / "False", tmp_path / "True", s[False], s[True])


def test_a_dead_worker_is_replaced_by_the_main_process(tmp_path, caplog):
    """Chunks of a worker that dies mid-replay (and those before the workers are up) are read
    by the main process: the same frames, a logged warning, no error."""
    from rowbag.io.reader import open_bag
    from rowbag.replay import Replayer

    bag = write_bag(tmp_path / "row.mcap", frames=150)

    def frames(pipeline: bool) -> tuple[list, object]:
        out, killed_at = [], None
        with open_bag(bag) as b, Replayer(b, Config(), pipeline=pipeline) as rep:
            for fr in rep.frames():
                out.append((fr.result.stamp, fr.result.row.status, fr.result.command.v, fr.result.command.w))
                pf = rep.prefetcher
                if pf is not None and killed_at is None and pf._state[0] == "ready" and pf._outstanding[0]:  # noqa: SLF001
                    pf._procs[0].kill()  # noqa: SLF001 - a crash, as the OOM killer would do
                    killed_at = len(out)
            return out, (rep.prefetcher, killed_at)

    serial, _ = frames(False)
    piped, (pf, killed_at) = frames(True)
    assert killed_at is not None and killed_at < 140, "worker 0 never got a chunk"
    assert piped == serial
    assert pf.chunks_read_in_main > 0
    assert "prefetch worker 0 stopped" in caplog.text


@pytest.mark.skipif(not hasattr(os, "nice"), reason="no os.nice on this platform")
def test_workers_run_at_lower_priority():
    """``replay.worker_nice`` is added to a worker's niceness (checked in a child process: it
    cannot be undone)."""
    code = ("import os; from rowbag.replay_prefetch import _lower_priority; base = os.nice(0); "
            "_lower_priority(3); after = os.nice(0); _lower_priority(0); print(after - base, os.nice(0) - after)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["3", "0"]

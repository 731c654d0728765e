"""Many bags: recursive discovery, staged outputs (a failed bag leaves nothing), skipping done
bags, runs.parquet, the pickling API, --quiet / --verbose, and the Ray executor on a local
instance (num_cpus=2): same outputs as the local pool, a corrupt bag as a failed row, a killed
worker retried, a second run skipping every bag."""

from __future__ import annotations

import json
import os
import pickle
import re
import signal
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rowbag.config import Config
from rowbag.errors import InputError
from rowbag.fleet.discovery import find_bags
from rowbag.fleet.executor import ExecutorSettings
from rowbag.fleet.run import replay_fleet
from rowbag.outputs.summary import deterministic_part
from tests.test_replay import write_row_bag

GOOD = {"2024-06-03/robotA/x": 0.1, "2024-06-03/robotB/y": -0.1, "2024-06-04/robotA/z": 0.2}
CORRUPT = "2024-06-04/robotB/bad"
OUTPUTS = ("frames.csv", "events.jsonl", "replay.mcap")


def write_corrupt(path: Path) -> Path:
    path.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)  # magic, then no record
    return path


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> Path:
    """fleet/<day>/<robot>/<bag>.mcap: three 1 s bags and a corrupt one."""
    root = tmp_path_factory.mktemp("fleet") / "fleet"
    for i, (name, offset) in enumerate(GOOD.items()):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        write_row_bag(root / f"{name}.mcap", offset, seconds=1.0, seed=i)
    (root / CORRUPT).parent.mkdir(parents=True)
    write_corrupt(root / f"{CORRUPT}.mcap")
    return root


@pytest.fixture(scope="module")
def local_run(fleet, tmp_path_factory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("local") / "out"
    result = replay_fleet([fleet], out, Config(), ExecutorSettings(jobs=2), timings=False)
    return out, result


def staging_leftovers(out: Path) -> list[Path]:
    return [p for p in out.rglob("*") if ".rowbag-tmp-" in p.name]


def test_discovery_is_recursive_and_a_ros2_bag_directory_is_one_bag(tmp_path):
    root = tmp_path / "fleet"
    (root / "day1" / "robotA").mkdir(parents=True)
    (root / "day1" / "robotA" / "x.mcap").write_bytes(b"")
    ros2 = root / "day2" / "run7"
    ros2.mkdir(parents=True)
    (ros2 / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (ros2 / "run7_0.mcap").write_bytes(b"")  # inside the ROS 2 bag: not a bag of its own
    killed = root / "day2" / "run8"  # a recording that was not closed: storage files, no metadata.yaml
    killed.mkdir()
    for i in range(2):
        (killed / f"run8_{i}.db3").write_bytes(b"")
    killed_mcap = root / "day2" / "run9"  # the same with MCAP storage, renamed after recording
    killed_mcap.mkdir()
    for i in range(2):
        (killed_mcap / f"rosbag2_2024_06_03_{i}.mcap").write_bytes(b"")
    old = root / "day1" / "out" / "x"  # a replay output below the tree: not searched
    old.mkdir(parents=True)
    (old / "summary.json").write_text("{}")
    (old / "replay.mcap").write_bytes(b"")
    (root / ".hidden.mcap").write_bytes(b"")
    found = find_bags([root])
    assert [(f.path.relative_to(root).as_posix(), f.name) for f in found] == [
        ("day1/robotA/x.mcap", "day1/robotA/x"), ("day2/run7", "day2/run7"), ("day2/run8", "day2/run8"),
        ("day2/run9", "day2/run9")]
    assert [f.name for f in find_bags([root / "day1" / "robotA" / "x.mcap", ros2])] == ["x", "run7"]
    (root / "empty").mkdir()
    with pytest.raises(InputError, match="holds no bags"):
        find_bags([root / "empty"])


def test_local_tree_outputs_table_and_failed_row(local_run, fleet):
    import pyarrow.parquet as pq

    out, result = local_run
    for name in GOOD:
        assert all((out / name / f).is_file() for f in OUTPUTS + ("summary.json",)), name
    assert not (out / CORRUPT).exists() and not staging_leftovers(out)
    table = pq.read_table(out / "runs.parquet").to_pylist()
    assert [r["name"] for r in table] == sorted([*GOOD, CORRUPT])
    rows = {r["name"]: r for r in table}
    bad = rows[CORRUPT]
    assert bad["status"] == "failed" and "truncated" in bad["error"] and "\n" not in bad["error"]
    assert bad["sha256"] and bad["frames"] is None
    for name in GOOD:
        r = rows[name]
        summary = json.loads((out / name / "summary.json").read_text())
        assert r["status"] == "ok" and r["error"] is None and r["frames"] == 10
        assert r["sha256"] == summary["bag"]["sha256"]
        assert r["command_error_w_vs_odom_mae"] == summary["command_error"]["w"]["vs_odom"]["mae"]
        assert r["row_status_ok"] == summary["row_status"]["ok"] and r["realtime_factor"] > 0
    assert (out / "runs.csv").read_text().splitlines()[0].startswith('"name","path","output","sha256"')


def test_readme_worst_bags_example_runs_on_the_table(local_run):
    out, _ = local_run
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    code = re.search(r"```python\n(import pandas.*?)```", readme, re.S).group(1)
    worst = ["2024-06-04/robotA/z", "2024-06-03/robotA/x", "2024-06-03/robotB/y"]  # by |offset|, then seed
    try:
        import pandas  # noqa: F401
    except ImportError:  # the same query with pyarrow
        import pyarrow.compute as pc
        import pyarrow.parquet as pq

        t = pq.read_table(out / "runs.parquet")
        t = t.filter(pc.equal(t["status"], "ok")).sort_by([("command_error_w_vs_odom_mae", "descending")])
        got = t.column("name").to_pylist()[:5]
    else:
        env: dict = {}
        exec(code.replace("out/runs.parquet", str(out / "runs.parquet")), env)
        got = list(env["worst"]["name"])
    assert got[0] == worst[0] and set(got) == set(worst)


def test_failed_replay_leaves_no_output_directory(fleet, tmp_path):
    from rowbag.replay import replay_bag

    out = tmp_path / "deep" / "x"
    with pytest.raises(InputError, match="no cloud frame"):
        replay_bag(fleet / "2024-06-03/robotA/x.mcap", out, Config(), start=50.0, progress=False)  # a 1 s bag
    assert not (tmp_path / "deep").exists()
    from rowbag.cli import app

    res = CliRunner().invoke(app, ["replay", str(fleet / "2024-06-03/robotA/x.mcap"), "-o", str(out), "--start", "50"])
    assert res.exit_code == 2 and "no cloud frame" in res.output and not (tmp_path / "deep").exists()
    assert not list(tmp_path.iterdir())


def test_done_bags_are_skipped_unless_forced_or_changed(fleet, tmp_path):
    one = tmp_path / "one"
    settings = ExecutorSettings()
    bag = [fleet / "2024-06-03/robotA/x.mcap"]
    assert replay_fleet(bag, one, Config(), settings, mcap=False).rows[0]["status"] == "ok"
    stamp = (one / "frames.csv").stat().st_mtime_ns
    assert replay_fleet(bag, one, Config(), settings, mcap=False).rows[0]["status"] == "skipped"
    assert (one / "frames.csv").stat().st_mtime_ns == stamp
    assert replay_fleet(bag, one, Config(), settings, mcap=True).rows[0]["status"] == "ok"  # replay.mcap missing
    assert replay_fleet(bag, one, Config(), settings, force=True).rows[0]["status"] == "ok"
    assert replay_fleet(bag, one, Config(), settings, end=0.5).rows[0]["status"] == "ok"  # another window
    changed = Config().replace(nmpc={"k_lane": 2.0})
    assert replay_fleet(bag, one, changed, settings, end=0.5).rows[0]["status"] == "ok"
    assert Config().replace(executor={"kind": "ray"}).hash() == Config().hash()  # how, not what
    assert sorted(p.name for p in one.iterdir()) == ["events.jsonl", "frames.csv", "replay.mcap", "runs.csv",
                                                     "runs.parquet", "summary.json"]


def test_configuration_and_jobs_pickle():
    from rowbag.fleet.tasks import BagJob

    cfg = Config().replace(nmpc={"v_max": 0.5}, executor={"kind": "ray", "max_retries": 1})
    back = pickle.loads(pickle.dumps(cfg))
    assert back == cfg and back.hash() == cfg.hash() and back.executor.max_retries == 1
    job = BagJob("replay", "a.mcap", "a", "out/a", cfg, 10, {"start": 1.0})
    assert pickle.loads(pickle.dumps(job)) == job
    import rowbag

    assert rowbag.replay_bag is __import__("rowbag.replay").replay.replay_bag and callable(rowbag.evaluate_bag)


def test_every_command_has_quiet_and_verbose_and_quiet_silences_the_bags(fleet, tmp_path):
    import typer

    from rowbag.cli import app

    for name, cmd in typer.main.get_command(app).commands.items():
        opts = {o for p in cmd.params for o in getattr(p, "opts", [])}
        assert {"--quiet", "--verbose"} <= opts, name
    good = [str(fleet / f"{n}.mcap") for n in list(GOOD)[:2]]
    res = CliRunner().invoke(app, ["replay", *good, "-o", str(tmp_path / "q"), "--no-mcap", "-q"])
    assert res.exit_code == 0 and res.output.strip() == "", res.output
    res = CliRunner().invoke(app, ["replay", *good, "-o", str(tmp_path / "q"), "--no-mcap"])
    assert res.exit_code == 0 and res.output.count("skipped (complete") == 2, res.output


def test_ray_missing_is_a_one_line_usage_error(fleet, tmp_path, monkeypatch):
    import sys

    from rowbag.cli import app

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    res = CliRunner().invoke(app, ["replay", str(fleet), "-o", str(tmp_path / "r"), "--executor", "ray"])
    assert res.exit_code == 2 and res.output.strip() == ("rowbag: error: --executor ray needs Ray, which is not "
                                                        "installed: pip install 'rowbag[ray]'")
    res = CliRunner().invoke(app, ["replay", str(fleet), "-o", str(tmp_path / "r"), "--executor", "dask"])
    assert res.exit_code == 2 and "local or ray" in res.output
    res = CliRunner().invoke(app, ["replay", str(fleet), "-o", str(tmp_path / "r"), "--ray-address", "127.0.0.1:6379"])
    assert res.exit_code == 2 and "--ray-address needs --executor ray" in res.output
    from rowbag.fleet.executor import _check_reachable

    with pytest.raises(InputError, match="cannot reach the Ray cluster at 127.0.0.1:1"):
        _check_reachable("127.0.0.1:1")  # nobody listens on port 1


# ----------------------------------------------------------------------------------------- Ray
@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray")  # in the test extra; skipped only where it cannot install
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def busy_ray_workers() -> list[int]:
    """PIDs of Ray worker processes running a bag (their title is the task name, ray::rowbag:replay:NAME)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if (d / "cmdline").read_bytes().startswith(b"ray::rowbag:"):
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


def test_ray_equals_local_survives_a_killed_worker_and_resumes(ray_instance, fleet, local_run, tmp_path):
    local_out, _ = local_run
    out = tmp_path / "ray"
    settings = ExecutorSettings(kind="ray", max_retries=2)
    result: dict = {}
    run = threading.Thread(target=lambda: result.update(r=replay_fleet([fleet], out, Config(), settings, timings=False)))
    run.start()
    killed = None
    deadline = time.monotonic() + 60
    while killed is None and run.is_alive() and time.monotonic() < deadline:
        busy = busy_ray_workers()
        if busy:
            killed = busy[0]
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.01)
    run.join(120)
    assert killed is not None, "no Ray worker was seen running a bag"
    rows = {r["name"]: r for r in result["r"].rows}
    assert rows[CORRUPT]["status"] == "failed" and "truncated" in rows[CORRUPT]["error"]
    for name in GOOD:
        assert rows[name]["status"] == "ok" and rows[name]["executor"] == "ray", rows[name]
        for f in OUTPUTS:
            assert (out / name / f).read_bytes() == (local_out / name / f).read_bytes(), (name, f)
        a, b = (json.loads((d / name / "summary.json").read_text()) for d in (out, local_out))
        assert deterministic_part(a) == deterministic_part(b)
    assert not staging_leftovers(out) and not (out / CORRUPT).exists()

    again = replay_fleet([fleet], out, Config(), settings, timings=False)
    assert {r["name"]: r["status"] for r in again.rows} == {**{n: "skipped" for n in GOOD}, CORRUPT: "failed"}


_RAY_CTRL_C = """
import _thread, json, sys, threading, time
from pathlib import Path

import ray

from rowbag.config import Config
from rowbag.fleet.executor import ExecutorSettings
from rowbag.fleet.run import replay_fleet
from tests.test_fleet import busy_ray_workers

fleet, out, marker = map(Path, sys.argv[1:4])
ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)


def interrupt_when_busy():
    deadline = time.monotonic() + 60
    while not busy_ray_workers() and time.monotonic() < deadline:
        time.sleep(0.01)
    _thread.interrupt_main()  # Ctrl-C in the driver


threading.Thread(target=interrupt_when_busy, daemon=True).start()
try:
    replay_fleet([fleet], out, Config(), ExecutorSettings(kind="ray"), force=True)
    interrupted = False
except KeyboardInterrupt:
    interrupted = True
deadline = time.monotonic() + 15
while busy_ray_workers() and time.monotonic() < deadline:  # cancelled tasks are gone
    time.sleep(0.1)
marker.write_text(json.dumps({"interrupted": interrupted, "busy_after": busy_ray_workers()}))
ray.shutdown()
"""


def test_ray_ctrl_c_cancels_the_outstanding_bags_and_leaves_no_partial_output(fleet, tmp_path):
    """In its own process: Ray's driver may abort on a task completing after it was cancelled
    ("Tried to complete task that was not pending", task_manager.cc), which must not end the
    test session; the checks are written to ``marker`` before the driver shuts down."""
    import subprocess
    import sys

    pytest.importorskip("ray")  # in the test extra; skipped only where it cannot install
    out, marker = tmp_path / "interrupted", tmp_path / "checked.json"
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")]))}
    proc = subprocess.run([sys.executable, "-c", _RAY_CTRL_C, str(fleet), str(out), str(marker)], cwd=root, env=env,
                          capture_output=True, text=True, timeout=180)
    assert marker.is_file(), (proc.returncode, proc.stderr[-2000:])
    checked = json.loads(marker.read_text())
    assert checked["interrupted"], "the replay finished before the Ctrl-C"
    assert not checked["busy_after"]
    assert not staging_leftovers(out)
    for name in GOOD:  # each bag is complete or absent
        d = out / name
        assert not d.exists() or (d / "summary.json").is_file(), name
    assert not (out / "runs.parquet").exists()


def test_local_pool_retries_the_bags_of_a_killed_worker(fleet, local_run, tmp_path):
    local_out, _ = local_run
    out = tmp_path / "pool"
    result: dict = {}
    run = threading.Thread(target=lambda: result.update(
        r=replay_fleet([fleet], out, Config(), ExecutorSettings(jobs=2, max_retries=2), timings=False)))
    run.start()
    me, killed = os.getpid(), None
    cmdline = Path("/proc/self/cmdline").read_bytes()
    deadline = time.monotonic() + 60
    while killed is None and run.is_alive() and time.monotonic() < deadline:
        for d in Path("/proc").iterdir():  # a pool worker: a forked child of this process (not a Ray daemon)
            try:
                if (d.name.isdigit() and int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == me
                        and (d / "cmdline").read_bytes() == cmdline):
                    # at once: its bags are still queued or running (after a delay a fast machine
                    # had finished all four, and nothing was left to retry)
                    os.kill(int(d.name), signal.SIGKILL)
                    killed = int(d.name)
                    break
            except (OSError, ValueError, IndexError):
                continue
        time.sleep(0.01)
    run.join(120)
    assert killed is not None
    rows = {r["name"]: r for r in result["r"].rows}
    assert rows[CORRUPT]["status"] == "failed"
    assert max(r["attempts"] for r in rows.values()) == 2  # the broken pool's bags ran again
    for name in GOOD:
        assert rows[name]["status"] == "ok", rows[name]
        assert (out / name / "frames.csv").read_bytes() == (local_out / name / "frames.csv").read_bytes()
    assert not staging_leftovers(out)


def test_ctrl_c_on_the_command_leaves_complete_bags_or_none(fleet, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "cc"
    proc = subprocess.Popen([sys.executable, "-m", "rowbag", "replay", str(fleet), "-o", str(out), "--jobs", "2"],
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while not staging_leftovers(out) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)  # until a bag is being written
    os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole process group
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130 and err.strip().splitlines()[-1] == "rowbag: error: interrupted", err
    assert "Traceback" not in err and not staging_leftovers(out)
    for name in GOOD:
        assert not (out / name).exists() or (out / name / "summary.json").is_file(), name

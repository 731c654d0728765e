"""rowbag replay on small synthetic MCAP bags: outputs, schema, ω sign vs the lateral offset,
determinism, parallel replay of a directory, bad input."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rowbag.config import Config
from rowbag.outputs.frames_csv import FRAME_COLUMNS
from tests.conftest import validate_against

T0 = 1.7e9


def write_row_bag(path: Path, offset: float = 0.0, seconds: float = 3.0, rate: float = 10.0, clouds: bool = True,
                  seed: int = 0, scale: float = 1.0) -> Path:
    """A straight row 2.5 m wide seen by a LIDAR 0.5 m above base_link; the rover is ``offset``
    metres LEFT of the row centre (so the rows appear shifted right). Odometry and cmd_vel at the
    cloud rate. ``scale``: cloud coordinates per metre (1000: a driver writing millimetres)."""
    from rowbag.io import messages as m
    from rowbag.io.mcap_writer import McapWriter
    from rowbag.types import Pose2D, Transform

    rng = np.random.default_rng(seed)
    with McapWriter(path) as w:
        w.write("/tf_static", m.TF_MESSAGE, m.tf_message([Transform("base_link", "lidar", (0.0, 0.0, 0.5), (0, 0, 0, 1), T0, True)]), T0)
        for i in range(int(seconds * rate)):
            t = T0 + i / rate
            if clouds:
                n = 3000
                x = rng.uniform(0.3, 6.0, n)
                side = np.where(rng.random(n) < 0.5, 1.0, -1.0)
                y = side * 1.25 - offset + rng.normal(0.0, 0.08, n)
                z = rng.uniform(-0.2, 1.2, n)
                xyz = (np.column_stack([x, y, z]) * scale).astype(np.float32)
                w.write("/points", m.POINTCLOUD2, m.point_cloud2(t, "lidar", xyz), t)
            w.write("/odom", m.ODOMETRY, m.odometry(t, "odom", "base_link", Pose2D(0.4 * i / rate, 0.0, 0.0), 0.4, 0.0), t + 0.001)
            w.write("/cmd_vel", m.TWIST, m.twist(0.4, 0.0), t + 0.002)
    return path


def rowbag_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rowbag", *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def left_bag(tmp_path_factory) -> Path:
    return write_row_bag(tmp_path_factory.mktemp("bags") / "left.mcap", offset=0.3)


@pytest.fixture(scope="module")
def left_replay(left_bag, tmp_path_factory) -> Path:
    from rowbag.replay import replay_bag

    out = tmp_path_factory.mktemp("out") / "left"
    replay_bag(left_bag, out, Config(), timings=False, progress=False)
    return out


def test_outputs_and_schema(left_replay):
    summary = json.loads((left_replay / "summary.json").read_text())
    validate_against(summary, "summary.schema.json")
    assert summary["frames"] == 30
    assert summary["roles"]["cloud"] == "/points" and summary["roles"]["cmd_vel"] == "/cmd_vel"
    assert summary["bag"]["cloud_source"] == "pointcloud2"
    assert summary["command_error"]["v"]["vs_recorded_cmd"]["n"] == 29  # none before the first cloud
    with open(left_replay / "frames.csv") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0].keys()) == FRAME_COLUMNS
    assert float(rows[0]["t"]) == 0.0 and float(rows[-1]["t"]) == pytest.approx(2.9)
    assert rows[0]["v_rec_cmd"] == "" and rows[0]["v_odom"] == ""  # nothing received before the first cloud
    assert rows[1]["v_rec_cmd"] == "0.400000" and rows[1]["v_odom"] == "0.400000"  # zero-order hold
    assert rows[0]["solve_ms"] == ""  # --no-timings
    for line in (left_replay / "events.jsonl").read_text().splitlines():
        ev = json.loads(line)
        assert set(ev) == {"t", "stamp", "kind", "data"}


def test_omega_sign_matches_lateral_offset(left_replay, tmp_path):
    from rowbag.replay import replay_bag

    right = write_row_bag(tmp_path / "right.mcap", offset=-0.3, seed=1)
    replay_bag(right, tmp_path / "right", Config(), progress=False, mcap=False)
    for d, sign in ((left_replay, -1.0), (tmp_path / "right", 1.0)):  # left of centre → turn right (w < 0)
        with open(d / "frames.csv") as f:
            rows = [r for r in csv.DictReader(f) if r["row_status"] == "ok"]
        assert len(rows) >= 20
        w = np.array([float(r["w_cmd"]) for r in rows[:10]])
        assert np.median(w) * sign > 0.05, (d, w)


def test_replay_mcap_readable(left_replay):
    from rowbag.io.reader import open_bag

    with open_bag(left_replay / "replay.mcap") as bag:
        assert {"/rowbag/cmd_vel", "/rowbag/rows", "/rowbag/obstacles", "/rowbag/nmpc/predicted"} <= set(bag.topics)
        assert bag.topics["/rowbag/cmd_vel"].msgtype == "geometry_msgs/msg/TwistStamped"
        msgs = list(bag.messages(topics=["/rowbag/nmpc/predicted"]))
        assert len(msgs) == 30 and len(msgs[0].msg.poses) > 1
        assert bag.start_time == pytest.approx(T0)  # on the recorded time line
        # opens alone in Foxglove: the frame tree and the mission state are in the file
        assert bag.topics["/tf"].msgtype == "tf2_msgs/msg/TFMessage"
        static = [t for bm in bag.messages(topics=["/tf_static"]) for t in bm.msg.transforms]
        assert [t.header.frame_id for t in static] == ["base_link"] and static[0].child_frame_id
        tf = [bm.msg.transforms[0] for bm in bag.messages(topics=["/tf"])]
        assert len(tf) >= 25 and {(t.header.frame_id, t.child_frame_id) for t in tf} == {("odom", "base_link")}
        states = [bm.msg.data for bm in bag.messages(topics=["/rowbag/mission_state"])]
        assert states and all(a != b for a, b in zip(states, states[1:]))  # written when it changes
        # the lane's obstacles and the path guard's points, one marker each per frame
        obstacles = [[mk.ns for mk in bm.msg.markers] for bm in bag.messages(topics=["/rowbag/obstacles"])]
        assert obstacles and all(ns == ["obstacles", "path_obstacles"] for ns in obstacles)


def test_deterministic_without_timings(left_bag, left_replay, tmp_path):
    from rowbag.outputs.summary import deterministic_part
    from rowbag.replay import replay_bag

    replay_bag(left_bag, tmp_path / "again", Config(), timings=False, progress=False)
    for name in ("frames.csv", "events.jsonl", "replay.mcap"):
        assert (left_replay / name).read_bytes() == (tmp_path / "again" / name).read_bytes(), name
    a = json.loads((left_replay / "summary.json").read_text())
    b = json.loads((tmp_path / "again" / "summary.json").read_text())
    assert deterministic_part(a) == deterministic_part(b)


def test_directory_in_parallel_and_bad_input(tmp_path):
    d = tmp_path / "bags"
    d.mkdir()
    write_row_bag(d / "a.mcap", 0.1, seconds=1.0)
    write_row_bag(d / "b.mcap", -0.1, seconds=1.0, seed=2)
    nocloud = write_row_bag(tmp_path / "nocloud.mcap", clouds=False, seconds=1.0)
    r = rowbag_cli("replay", str(d), "-o", str(tmp_path / "out"), "--jobs", "2", "--no-mcap")
    assert r.returncode == 0, r.stderr
    for name in ("a", "b"):
        validate_against(json.loads((tmp_path / "out" / name / "summary.json").read_text()), "summary.schema.json")
    r = rowbag_cli("replay", str(nocloud), "-o", str(tmp_path / "x"))
    assert r.returncode == 2
    assert "no point cloud" in r.stderr and "/odom (nav_msgs/msg/Odometry)" in r.stderr and "/cmd_vel" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = rowbag_cli("replay", str(tmp_path / "missing.mcap"), "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "not found" in r.stderr


@pytest.mark.parametrize("offset", [0.3, -0.3])
def test_simulated_scripted_offset_gives_corrective_omega(tmp_path, offset):
    """Scripted driver on a simulated straight row held ``offset`` m left of the centre: rowbag's
    command steers back (ω < 0 when left of the centre, ω > 0 when right)."""
    from rowbag.replay import replay_bag
    from rowbag.sim.simulate import SimOptions, simulate

    cfg = Config().replace(sim={"offset_amplitude": 0.0})
    res = simulate(SimOptions(world="straight", sensor="d435", duration=4.0, offset=offset, image_mode="cloud",
                              targets=0, sensor_rate=5.0), cfg, tmp_path / "sim.mcap")
    summary = replay_bag(res.mcap, tmp_path / "out", Config(), progress=False, mcap=False)
    validate_against(summary, "summary.schema.json")
    with open(tmp_path / "out" / "frames.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["row_status"] in ("ok", "one_side")]
    assert len(rows) >= 10
    w = np.median([float(r["w_cmd"]) for r in rows])
    assert np.sign(w) == -np.sign(offset) and abs(w) > 0.05


def test_depth_images_only_bag_and_targets(tmp_path):
    """No PointCloud2: each depth image (with CameraInfo) becomes the cloud; RGB-D pairs feed the
    target detector, whose event reaches events.jsonl and replay.mcap."""
    from rowbag.io.reader import open_bag
    from rowbag.replay import replay_bag
    from rowbag.sim.simulate import SimOptions, simulate

    res = simulate(SimOptions(world="straight", sensor="d435", duration=6.0, image_mode="images", targets=1,
                              sensor_rate=5.0), Config(), tmp_path / "img.mcap")
    s = replay_bag(res.mcap, tmp_path / "out", Config(), progress=False)
    assert s["bag"]["cloud_source"] == "depth" and s["roles"]["cloud"] is None
    assert s["frames"] >= 25 and s["row_status"].get("ok", 0) >= 20
    events = [json.loads(x) for x in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    targets = [e for e in events if e["kind"] == "target_detected"]
    assert len(targets) == 1 and s["events"]["target_detected"] == 1
    with open_bag(tmp_path / "out" / "replay.mcap") as bag:
        assert bag.topics["/rowbag/targets"].count >= 1


def test_malformed_cloud_is_counted_and_skipped(tmp_path):
    from rowbag.io.mcap_writer import McapWriter
    from rowbag.replay import replay_bag

    bag = write_row_bag(tmp_path / "ok.mcap", seconds=1.0)
    broken = tmp_path / "broken.mcap"
    from rowbag.io.reader import open_bag

    with open_bag(bag) as src, McapWriter(broken) as w:
        for i, bm in enumerate(src.messages()):
            if bm.topic == "/points" and i == 7:
                bm.msg.data = bm.msg.data[:10]  # truncated point data
            w.write(bm.topic, bm.msgtype, bm.msg, bm.log_time)
    s = replay_bag(broken, tmp_path / "out", Config(), progress=False, mcap=False)
    assert s["frames"] == 9
    assert s["warnings"] == {"replay:/points": 1}


def test_output_writers_format(tmp_path):
    """frames.csv number formatting / NaN → empty, events.jsonl canonical JSON, target markers."""
    import math

    from rowbag.outputs.events_jsonl import EventsJsonlWriter
    from rowbag.outputs.frames_csv import FrameRecord, FramesCsvWriter, float_column, read_frames_csv
    from rowbag.outputs.replay_mcap import target_of
    from rowbag.types import MissionEvent

    values = {c: math.nan for c in FRAME_COLUMNS}
    values.update(t=0.5, stamp=T0 + 0.5, v_cmd=0.1234567, row_status="ok", solve_status="ok", control_source="nmpc",
                  mission_state="navigating", n_points=10, n_obstacles=0, n_path_obstacles=0, iterations=3, n_events=0, solve_ms=1.0)
    with FramesCsvWriter(tmp_path / "f.csv") as w:
        w.write(FrameRecord(**values))
    line = (tmp_path / "f.csv").read_text().splitlines()[1].split(",")
    assert line[:4] == ["0.500000", "1700000000.500000", "0.123457", ""]
    cols = read_frames_csv(tmp_path / "f.csv")
    assert math.isnan(float_column(cols, "w_cmd")[0]) and float_column(cols, "solve_ms") == [1.0]
    ev = MissionEvent(T0 + 1.0, "target_detected", {"id": 2, "position_odom": np.array([1.0, 2.0, 0.3])})
    with EventsJsonlWriter(tmp_path / "e.jsonl") as w:
        w.write(ev, T0)
    assert (tmp_path / "e.jsonl").read_text() == \
        '{"data":{"id":2,"position_odom":[1.0,2.0,0.3]},"kind":"target_detected","stamp":1700000001.0,"t":1.0}\n'
    assert target_of(ev) == (2, (1.0, 2.0, 0.3))
    assert target_of(MissionEvent(0.0, "start", {})) == (None, None)


@pytest.mark.parametrize("name", ["straight_vlp16", "straight_d435_fruitbox"])
def test_sample_data_replay_validates(tmp_path, name):
    from rowbag.replay import replay_bag
    from tests.conftest import SAMPLE_DATA

    bag = SAMPLE_DATA / f"{name}.mcap"
    if not bag.is_file():
        pytest.skip(f"{bag} not available")
    s = replay_bag(bag, tmp_path / name, Config(), end=12.0, progress=False)
    validate_against(s, "summary.schema.json")
    assert s["frames"] >= 50 and s["row_status"].get("ok", 0) >= 0.5 * s["frames"]
    assert s["command_error"]["w"]["vs_odom"]["n"] >= 50


def test_a_cloud_in_millimetres_says_where_to_look(tmp_path, caplog):
    """Every point outside the crop box (a driver writing millimetres): the never-started warning
    names the cloud's units; with frames.cloud_scale the same bag drives."""
    from rowbag.replay import replay_bag

    bag = write_row_bag(tmp_path / "mm.mcap", seconds=1.0, scale=1000.0)
    with caplog.at_level("WARNING"):
        s = replay_bag(bag, tmp_path / "out", Config(), progress=False, mcap=False)
    (msg,) = [r.getMessage() for r in caplog.records if "never started" in r.getMessage()]
    assert "empty" in msg and "frames.cloud_scale" in msg
    fixed = replay_bag(bag, tmp_path / "fixed", Config().replace(frames={"cloud_scale": 0.001}), progress=False, mcap=False)
    assert s["row_status"] == {"empty": s["frames"]} and fixed["row_status"].get("ok", 0) > 0
    assert "mission: never started" not in fixed["warnings"]


def test_a_mission_that_never_starts_is_a_warning_with_the_reason(left_replay, tmp_path, caplog):
    """Row lines that are never trusted keep the mission waiting for the whole bag: the summary
    and stderr say so once, with the most frequent reason, instead of a silent run of v = 0."""
    from rowbag.replay import replay_bag

    bag = write_row_bag(tmp_path / "row.mcap", seconds=1.0)
    doubtful = Config().replace(rows={"min_confidence": 1.0})  # no line is ever confident enough
    with caplog.at_level("WARNING"):
        s = replay_bag(bag, tmp_path / "out", doubtful, progress=False, mcap=False)
    assert s["mission_state"] == {"waiting": s["frames"]}
    assert s["warnings"] == {"mission: never started": 1}
    validate_against(json.loads((tmp_path / "out" / "summary.json").read_text()), "summary.schema.json")
    (msg,) = [r.getMessage() for r in caplog.records if "never started" in r.getMessage()]
    assert f"in any of the {s['frames']} frames" in msg and "low confidence" in msg
    default = json.loads((left_replay / "summary.json").read_text())
    assert "mission: never started" not in default["warnings"] and default["mission_state"].get("navigating")

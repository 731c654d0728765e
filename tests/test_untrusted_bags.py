"""Issue 16: what a bag says about itself is checked, and what a user types is checked.

One test (or a few) per numbered case of the issue: a summary that hides a topic (1), a chunk
present twice (2), statistics that lie (3), time windows keeping the missing-data check (4),
the CRC of a truncated file's last chunk (5), bags without checksums (6), odd header stamps and
frames missing from TF (7), the same messages from MCAP, ROS 1 and db3 (8), input problems that
were internal errors (10), configuration ranges (11), Ctrl-C (12)."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rowbag.cli import Interrupts, app
from rowbag.config import Config, load_config
from rowbag.errors import ConfigError
from rowbag.io import messages as M
from rowbag.io.reader import open_bag
from rowbag.io.stamps import StampGuard
from rowbag.replay import Replayer
from rowbag.types import Pose2D, Transform
from tests.bags import T0, camera_tf, write_bag, write_mcap
from tests.conftest import validate_against
from tests.mcap_mutants import assemble, layout
from tests.test_fuzz_bags import StubNavigator, output, small_bag


def cli(*args: object):
    return CliRunner().invoke(app, [str(a) for a in args])


def one_error(res, match: str, code: int = 2) -> None:
    out = res.output + res.stderr
    assert "Traceback" not in out and "internal error" not in out, out
    assert res.exit_code == code, out
    errors = [line for line in res.stderr.splitlines() if line.startswith("rowbag: error:")]
    assert len(errors) == 1 and re.search(match, errors[0]), out


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    return small_bag(tmp_path_factory.mktemp("u") / "small.mcap")


@pytest.fixture(scope="module")
def reference(bag):
    out, warned = output(bag)
    assert not warned
    return out


def warnings_of(path: Path) -> dict[str, int]:
    with open_bag(path) as b:
        list(b.messages())
        return dict(b.warnings.counts)


# ------------------------------------------------------------------- 1-3: summary and indexes


def test_1_a_byte_changed_in_the_summary_hides_no_topic(bag, reference, tmp_path):
    """/tf_static's channel record in the summary loses its name: the summary CRC fails and the
    channels come from the records written with the data."""
    data = bytearray(bag.read_bytes())
    at = data.index(b"/tf_static", layout(bytes(data)).summary_start)
    data[at + 3] ^= 0x20
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    out, warned = output(bad)
    assert out == reference and warned
    assert "summary:crc" in warnings_of(bad)


def test_1_a_summary_without_crc_that_lies_about_a_channel_is_overruled(bag, reference, tmp_path):
    lay = layout(bag.read_bytes())
    s = lay.summary
    cid = next(c for c, ch in s.channels.items() if ch.topic == "/tf_static")
    channels = dict(s.channels)
    channels[cid] = dataclasses.replace(channels[cid], topic="/tf_stbtic")
    blob = bytearray(assemble(bag.read_bytes()[:lay.summary_start], s, list(s.chunk_indexes), s.statistics, channels))
    blob[-12:-8] = bytes(4)  # no summary CRC (some writers write none)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(blob))
    out, warned = output(bad)
    assert out == reference
    assert "summary:channels" in warnings_of(bad)
    with open_bag(bad) as b:
        assert "/tf_static" in b.topics and "/tf_stbtic" not in b.topics
        assert "summary section has no CRC" in b.integrity["note"]


@pytest.mark.parametrize("summary", ["indexed", "none"])
def test_2_a_chunk_present_twice_is_read_once(bag, reference, tmp_path, summary):
    from tests.mcap_mutants import DATA_END_SIZE, _reindex

    data = bag.read_bytes()
    lay = layout(data)
    off, length = lay.chunks[2]
    section = data[:lay.summary_start]
    body_end = len(section) - DATA_END_SIZE
    doubled = section[:body_end] + section[off:off + length] + section[body_end:]
    bad = tmp_path / "dup.mcap"
    bad.write_bytes(_reindex(doubled, lay.summary) if summary == "indexed" else doubled)
    out, warned = output(bad)
    assert out == reference and warned
    counts = warnings_of(bad)
    assert "duplicate:chunk" in counts
    if summary == "none":  # and the truncation message counts what is really there
        with open_bag(bad) as b:
            assert b.warnings.first["truncated"].count(f"read {sum(t.count for t in b.topics.values())} ") == 1
            assert b.message_count == len(reference[1])


def test_3_summary_statistics_are_hints(bag, reference, tmp_path):
    lay = layout(bag.read_bytes())
    s, st = lay.summary, lay.summary.statistics
    counts = {k: v + 5 for k, v in st.channel_message_counts.items()}
    lie = dataclasses.replace(st, message_start_time=st.message_start_time + 3_000_000_000, channel_message_counts=counts,
                              message_count=sum(counts.values()))
    bad = tmp_path / "lie.mcap"
    bad.write_bytes(assemble(bag.read_bytes()[:lay.summary_start], s, list(s.chunk_indexes), lie))
    out, _ = output(bad)
    assert out == reference  # start time (so every t) and counts from the data
    assert {"summary:statistics", "summary:time"} <= set(warnings_of(bad))
    res = cli("info", bad, "--json")
    info = json.loads(res.stdout)
    assert info["message_count"] == len(reference[1]) and info["start_time"] == pytest.approx(T0)
    assert any(w["key"] == "summary:time" for w in info["warnings"])


# ------------------------------------------------------------------------ 4: time windows


@pytest.mark.parametrize("fmt", ["mcap-ros2", "rosbag1", "rosbag2-db3", "rosbag2-mcap"])
def test_4_a_time_window_keeps_the_missing_data_check(tmp_path, fmt):
    msgs = [("/odom", M.ODOMETRY, M.odometry(T0 + 0.1 * i, "odom", "base_link", Pose2D(0, 0, 0), 0.1, 0), T0 + 0.1 * i)
            for i in range(20)]
    path = write_bag(tmp_path / "b", fmt, msgs)
    with open_bag(path) as b:
        assert len(list(b.messages(start=0.5, end=1.5))) == 10 and not b.warnings
        raw = b._raw
        b._raw = lambda *a: (m for k, m in enumerate(raw(*a)) if k != 3)  # storage that loses a message
        assert len(list(b.messages(start=0.5, end=1.5))) == 9
        assert "only 9 of the 10 indexed messages in the time window" in b.warnings.first["missing:/odom"]


# ------------------------------------------------------------------ 5-6: checksums


def _cut_after_last_chunk(data: bytes) -> tuple[bytes, tuple[int, int]]:
    lay = layout(data)
    off, length = lay.chunk_records[-1]
    return data[:off + length], (off, length)


def test_5_the_last_chunk_of_a_truncated_file_is_crc_checked(bag, tmp_path):
    cut, (off, length) = _cut_after_last_chunk(bag.read_bytes())
    good = tmp_path / "cut.mcap"
    good.write_bytes(cut)
    flipped = bytearray(cut)
    flipped[off + length - 5] ^= 0x04  # inside the last chunk's compressed data
    bad = tmp_path / "cut_flipped.mcap"
    bad.write_bytes(bytes(flipped))
    with open_bag(good) as g, open_bag(bad) as b:
        assert g.truncated and b.truncated
        n_good, n_bad = len(list(g.messages())), len(list(b.messages()))
        assert n_bad < n_good and "corrupt" in b.warnings.counts


def test_6_bags_without_checksums_say_so(tmp_path, bag):
    from mcap.writer import Writer

    from rowbag.io.typestore import ros2_store

    plain = tmp_path / "nocrc.mcap"
    store = ros2_store()
    with open(plain, "wb") as f:
        w = Writer(f, enable_crcs=False)
        w.start("ros2", "test")
        sid = w.register_schema(M.ODOMETRY, "ros2msg", store.generate_msgdef(M.ODOMETRY, ros_version=2)[0].encode())
        cid = w.register_channel("/odom", "cdr", sid)
        for i in range(3):
            odom = M.odometry(T0 + i, "odom", "base_link", Pose2D(0, 0, 0), 0.1, 0)
            w.add_message(cid, int((T0 + i) * 1e9), bytes(store.serialize_cdr(odom, M.ODOMETRY)), int((T0 + i) * 1e9))
        w.finish()
    msgs = [("/odom", M.ODOMETRY, M.odometry(T0 + i, "odom", "base_link", Pose2D(0, 0, 0), 0.1, 0), T0 + i) for i in range(3)]
    cases = {"all": bag, "none": plain, "rosbag1": write_bag(tmp_path / "r1", "rosbag1", msgs),
             "rosbag2-db3": write_bag(tmp_path / "r2", "rosbag2-db3", msgs)}
    for case, path in cases.items():
        res = cli("info", path, "--json")
        assert res.exit_code == 0, res.output
        info = json.loads(res.stdout)
        validate_against(info, "info.schema.json")
        assert info["integrity"]["checksums"] == ("all" if case == "all" else "none"), info["integrity"]
        if case != "all":
            assert "cannot be detected" in info["integrity"]["note"]
        text = cli("info", path).stdout
        assert "integrity:" in text


def test_6_summary_json_records_the_integrity(tmp_path):
    from tests.test_replay import write_row_bag

    bag = write_row_bag(tmp_path / "row.mcap", seconds=1.0)
    res = cli("replay", bag, "-o", tmp_path / "out", "--no-mcap")
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    validate_against(summary, "summary.schema.json")
    assert summary["bag"]["integrity"]["checksums"] == "all"


# ---------------------------------------------------------------------- 7: time stamps, TF


def test_7_stamp_rules():
    warned = []
    guard = StampGuard(5.0, lambda key, message: warned.append(message))
    assert guard("/p", 100.0, 100.01) == 100.0  # trusted
    assert guard("/p", 0.0, 100.1) == 100.1  # zero
    assert guard("/p", 99.0, 100.2) == 100.2  # backwards
    assert guard("/p", 100.3, 100.3) == 100.3
    assert guard("/p", 50.0, 100.4) == 100.4  # far from the log time
    assert guard("/q", float("nan"), 1.0) == 1.0
    assert [re.search(r"is 0|backwards|from the log time|not finite", m).group(0) for m in warned] == \
        ["is 0", "backwards", "from the log time", "not finite"]


def _frames(path: Path) -> list:
    with open_bag(path) as b:
        rep = Replayer(b, Config(), navigator=StubNavigator(), pipeline=False)
        return [fr.result for fr in rep.frames()], dict(b.warnings.counts), dict(b.warnings.first)


@pytest.mark.parametrize("kind", ["zero", "backwards", "far"])
def test_7_untrusted_cloud_stamps_go_on_the_log_time(tmp_path, kind):
    msgs = [("/tf_static", M.TF_MESSAGE, M.tf_message(camera_tf(T0)), T0)]
    for i in range(6):
        log = T0 + 0.1 * i + 0.01
        stamp = {"zero": 0.0 if i == 3 else log - 0.01, "backwards": log - (0.5 if i == 3 else 0.01),
                 "far": log - 0.01 - (3600.0 if i >= 2 else 0.0)}[kind]
        msgs.append(("/points", M.POINTCLOUD2, M.point_cloud2(stamp, "camera_color_optical_frame",
                                                              np.ones((10, 3), np.float32)), log))
    frames, counts, _ = _frames(write_mcap(tmp_path / "s.mcap", msgs))
    stamps = [f[0] for f in frames]
    logs = [m[3] for m in msgs[1:]]
    assert all(s > T0 - 1 for s in stamps) and stamps == sorted(stamps)
    bad = {"zero": [3], "backwards": [3], "far": [2, 3, 4, 5]}[kind]
    for i, s in enumerate(stamps):
        assert s == pytest.approx(logs[i] if i in bad else logs[i] - 0.01)
    assert counts["stamp:/points"] == len(bad)


def test_7_a_frame_missing_from_tf_is_a_counted_warning_naming_the_fallback(tmp_path):
    msgs = [("/tf_static", M.TF_MESSAGE, M.tf_message(camera_tf(T0)), T0)]
    msgs += [("/points", M.POINTCLOUD2, M.point_cloud2(T0 + 0.1 * i, "lidar_top", np.ones((10, 3), np.float32)), T0 + 0.1 * i)
             for i in range(1, 5)]
    frames, counts, first = _frames(write_mcap(tmp_path / "tf.mcap", msgs))
    assert len(frames) == 4 and counts["tf:lidar_top"] == 4
    assert "frames.sensor_translation [0.3, 0.0, 0.5]" in first["tf:lidar_top"]


# ----------------------------------------------------------- 8: the same messages, any format


def tied_messages(n: int = 25) -> list:
    """cloud, cmd_vel and odometry sharing log times (the case where readers used to disagree)."""
    rng = np.random.default_rng(11)
    tf = [Transform("base_link", "lidar", (0.0, 0.0, 0.5), (0, 0, 0, 1), T0, True)]
    out = [("/tf_static", M.TF_MESSAGE, M.tf_message(tf), T0)]
    for i in range(n):
        t = T0 + 0.1 * i
        x = rng.uniform(0.3, 6.0, 1500)
        y = np.where(rng.random(1500) < 0.5, 1.25, -1.25) + rng.normal(0, 0.05, 1500)
        xyz = np.column_stack([x, y, rng.uniform(-0.2, 1.2, 1500)]).astype(np.float32)
        out += [("/points", M.POINTCLOUD2, M.point_cloud2(t, "lidar", xyz), t),
                ("/cmd_vel", M.TWIST, M.twist(0.3 + 0.004 * i, 0.01 * i), t),
                ("/odom", M.ODOMETRY, M.odometry(t, "odom", "base_link", Pose2D(0.04 * i, 0, 0), 0.3 + 0.003 * i, 0.0), t)]
    return out


def test_8_the_same_messages_give_the_same_outputs_from_every_container(tmp_path):
    msgs = tied_messages()
    outputs = {}
    for order, fmt in (("as recorded", "mcap-ros2"), ("reversed", "rosbag1"), ("as recorded", "rosbag2-db3")):
        seq = msgs if order == "as recorded" else msgs[::-1]  # ties written in the other order
        path = write_bag(tmp_path / fmt, fmt, sorted(seq, key=lambda m: m[3]))
        out = tmp_path / f"out-{fmt}"
        res = cli("replay", path, "-o", out, "--no-mcap", "--no-timings")
        assert res.exit_code == 0, res.output
        outputs[fmt] = (out / "frames.csv").read_text()
    assert outputs["mcap-ros2"] == outputs["rosbag1"] == outputs["rosbag2-db3"]
    rows = list(csv.DictReader(outputs["mcap-ros2"].splitlines()))
    # tie-break: topic names in order, /cmd_vel < /odom < /points: the cloud sees this instant's command
    assert [float(r["v_rec_cmd"]) for r in rows[:3]] == pytest.approx([0.3, 0.304, 0.308])


# ------------------------------------------------------------ 10-11: input problems, config


def test_10_input_problems_are_exit_2_one_line(bag, tmp_path):
    one_error(cli("replay", bag, "-o", tmp_path / "o", "--end", "inf"), "--end must be a finite number")
    binary = tmp_path / "cfg.bin"
    binary.write_bytes(bytes(range(256)) * 4)
    one_error(cli("replay", bag, "-o", tmp_path / "o", "--config", binary), "not a YAML text file|not valid YAML")
    one_error(cli("config", "--config", binary), "not a YAML text file|not valid YAML")
    (tmp_path / "d").mkdir()
    one_error(cli("viz", bag, "-o", tmp_path / "d"), "is a directory")


def test_10_a_schema_with_a_renamed_field_is_not_an_internal_error(tmp_path):
    from mcap.writer import Writer

    from rowbag.io.typestore import ros2_store

    store = ros2_store()
    text = store.generate_msgdef(M.POINTCLOUD2, ros_version=2)[0].replace("uint32 point_step", "uint32 point_stride")
    path = tmp_path / "renamed.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start("ros2", "test")
        cid = w.register_channel("/points", "cdr", w.register_schema(M.POINTCLOUD2, "ros2msg", text.encode()))
        for i in range(3):
            msg = M.point_cloud2(T0 + i, "lidar", np.ones((5, 3), np.float32))
            t = int((T0 + i) * 1e9)
            w.add_message(cid, t, bytes(store.serialize_cdr(msg, M.POINTCLOUD2)), t)
        w.finish()
    res = cli("replay", path, "-o", tmp_path / "o", "--no-mcap")
    one_error(res, "no cloud frame could be replayed")
    assert "does not have the layout of its type" in res.stderr


@pytest.mark.parametrize("yaml_text,match", [
    ("nmpc: {horizon: 100000000}", r"'nmpc\.horizon' must be in \[2, 200\]"),
    ("rows: {min_height: 1.0, crop_min_height: 1.2, max_height: 0.5}", r"'rows\.crop_min_height' .* must be below 'rows\.max_height'"),
    ("rows: {max_range: -3}", r"'rows\.max_range' must be in \(0, 1000\]"),
    ("rows: {voxel_size: 0.001}", r"crop box .* voxels"),
    ("sim: {camera_rate: 0}", r"'sim\.camera_rate' must be in"),
    ("replay: {workers: 1000}", r"'replay\.workers' must be in"),
])
def test_11_config_ranges_are_checked_by_config_and_every_command_alike(bag, tmp_path, yaml_text, match):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml_text + "\n")
    with pytest.raises(ConfigError, match=match):
        load_config(cfg)
    one_error(cli("config", "--config", cfg), match)
    one_error(cli("replay", bag, "-o", tmp_path / "o", "--config", cfg, "--no-mcap"), match)
    one_error(cli("info", bag, "--config", cfg), match)


def test_11_numbers_written_with_an_exponent_are_numbers(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("rows:\n  voxel_size: 1e-1\nnmpc:\n  tol: 1E-6\n  slack_weight: 1e3\n")
    c = load_config(cfg)
    assert (c.rows.voxel_size, c.nmpc.tol, c.nmpc.slack_weight) == (0.1, 1e-6, 1000.0)
    res = cli("config", "--config", cfg)
    assert res.exit_code == 0 and "voxel_size: 0.1" in res.stdout


def test_11_defaults_and_flag_overrides_pass_the_same_checks():
    Config()  # the defaults are in range
    with pytest.raises(ConfigError, match="nmpc.horizon"):
        Config().replace(nmpc={"horizon": 1})


# --------------------------------------------------------------------------------- 12: Ctrl-C


def test_12_ctrl_c_is_raised_again_when_a_library_swallows_it():
    """casadi catches a KeyboardInterrupt raised inside a solve; the CLI raises it again."""
    swallowed = 0
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt), Interrupts():
        while time.monotonic() - t0 < 10:
            try:
                if swallowed == 0:
                    os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.01)
            except KeyboardInterrupt:
                if swallowed == 0:
                    swallowed += 1  # as casadi does
                    continue
                raise
    assert swallowed == 1 and time.monotonic() - t0 < 5
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_12_ctrl_c_stops_viz_with_one_line_and_exit_130(tmp_path):
    from tests.test_replay import write_row_bag

    bag = write_row_bag(tmp_path / "long.mcap", seconds=60.0)
    rrd = tmp_path / "v.rrd"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen([sys.executable, "-m", "rowbag", "viz", str(bag), "-o", str(rrd)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (rrd.exists() and rrd.stat().st_size > 0) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    time.sleep(1.0)  # frames being logged
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("rowbag: warning:")]
    assert proc.returncode == 130, err
    assert lines == ["rowbag: error: interrupted"], err

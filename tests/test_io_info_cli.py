"""``rowbag info`` through the real CLI entry point: output, JSON schema, and every bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from rowbag.cli import main
from rowbag.io import messages as M
from rowbag.io.mcap_writer import McapWriter
from tests.bags import rover_messages, write_bag, write_mcap
from tests.conftest import validate_against


def run(args: list[str], capsys) -> tuple[int, str, str]:
    old = sys.argv
    sys.argv = ["rowbag", *map(str, args)]
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = old
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def rover_bag(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp("info") / "rover", "rosbag2-db3", rover_messages())


def test_info_json_matches_schema_and_content(rover_bag, capsys):
    code, out, err = run(["info", rover_bag, "--json"], capsys)
    assert code == 0, err
    info = json.loads(out)
    validate_against(info, "info.schema.json")
    assert info["format"] == "rosbag2-db3" and info["duration_s"] == pytest.approx(0.407, abs=1e-6)
    roles = {t["name"]: t["role"] for t in info["topics"]}
    assert roles["/camera/depth/color/points"] == "cloud" and roles["/gps/fix"] == "gps" and roles["/cmd_vel"] == "cmd_vel"
    gps = info["gps"]
    assert gps["status_counts"] == {"no_fix": 1, "fix": 0, "sbas_fix": 0, "gbas_fix": 4}
    assert gps["fix_fraction"] == pytest.approx(0.8) and gps["rtk_fraction"] == pytest.approx(0.8)
    odom = next(t for t in info["topics"] if t["name"] == "/odom")
    assert odom["count"] == 5 and odom["rate_hz"] == pytest.approx(4 / 0.407, rel=1e-6)


def test_info_table_for_humans(rover_bag, capsys):
    code, out, _ = run(["info", rover_bag], capsys)
    assert code == 0 and "rosbag2-db3" in out and "/gps/fix" in out and "80.0% with fix" in out


def test_info_topic_override_by_flag_and_config(rover_bag, tmp_path, capsys):
    code, out, _ = run(["info", rover_bag, "--json", "--rgb-topic", "/camera/aligned_depth_to_color/image_raw"], capsys)
    assert code == 0 and json.loads(out)["roles"]["rgb"] == "/camera/aligned_depth_to_color/image_raw"
    cfg = tmp_path / "c.yaml"
    cfg.write_text("topics:\n  cmd_vel: /odom\n")
    code, _, err = run(["info", rover_bag, "-c", cfg], capsys)
    _one_line_error(code, err, "--cmd-vel-topic /odom is nav_msgs/msg/Odometry; the cmd_vel role needs")
    cfg.write_text("topics:\n  gps: /odom\n")
    code, out, _ = run(["info", rover_bag, "-c", cfg, "--gps-topic", "/gps/fix", "--json"], capsys)
    assert code == 0 and json.loads(out)["roles"]["gps"] == "/gps/fix"  # the flag wins over the file


def _one_line_error(code: int, err: str, match: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rowbag: error: ") and match in lines[0], err
    assert "Traceback" not in err


@pytest.mark.parametrize("case,match", [
    ("missing", "no such file or directory"),
    ("not_a_bag_dir", "is a directory but not a ROS 2 bag"),
    ("random_bytes", "is not a bag: unrecognised content"),
    ("empty_file", "is empty (0 bytes)"),
    ("no_messages", "contains no messages"),
    ("empty_bag_dir", "contains no messages"),
    ("truncated_nothing_left", "holds no recoverable message"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, case, match, capsys):
    p = tmp_path / case
    if case == "not_a_bag_dir":
        p.mkdir()
        (p / "notes.txt").write_text("hello")
    elif case == "random_bytes":
        p.write_bytes(np.random.default_rng(1).integers(0, 256, 10_000, dtype=np.uint8).tobytes())
    elif case == "empty_file":
        p.touch()
    elif case == "no_messages":
        p = p.with_suffix(".mcap")
        with McapWriter(p) as w:
            w.declare("/points", M.POINTCLOUD2)  # a channel, but no message
    elif case == "empty_bag_dir":
        p = write_bag(p, "rosbag2-db3", [])
    elif case == "truncated_nothing_left":
        full = write_mcap(tmp_path / "full.mcap", rover_messages())
        p.write_bytes(full.read_bytes()[:200])
    _one_line_error(*run(["info", p], capsys)[::2], match)


def test_missing_role_and_bad_override_exit_2(rover_bag, tmp_path, capsys):
    only_odom = write_mcap(tmp_path / "odom.mcap", [m for m in rover_messages() if m[0] == "/odom"])
    code, _, err = run(["info", only_odom, "--require", "cloud"], capsys)
    _one_line_error(code, err, "bag has no cloud topic; it has: /odom (nav_msgs/msg/Odometry)")
    code, _, err = run(["info", rover_bag, "--cloud-topic", "/nope"], capsys)
    _one_line_error(code, err, "--cloud-topic /nope: bag has no such topic; it has:")


def test_truncated_mcap_warns_and_reports_what_was_recovered(tmp_path):
    """Through a real process, so the warning is seen on stderr as a user sees it."""
    full = write_mcap(tmp_path / "full.mcap", rover_messages(), chunk_size=2000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 3])
    proc = subprocess.run([sys.executable, "-m", "rowbag", "info", str(cut), "--json"], capture_output=True, text=True, timeout=120)
    info = json.loads(proc.stdout)
    validate_against(info, "info.schema.json")
    assert proc.returncode == 0 and info["truncated"] and 0 < info["message_count"] < len(rover_messages())
    assert proc.stderr.startswith("rowbag: warning: ") and proc.stderr.count("\n") == 1 and "truncated" in proc.stderr


def test_undecodable_gps_message_is_skipped_counted_and_warned_once(tmp_path, capsys, caplog):
    path = tmp_path / "bad_gps.mcap"
    with McapWriter(path) as w:
        for i in range(3):
            w.write("/fix", M.NAV_SAT_FIX, M.nav_sat_fix(i, "gps", 53.0, -0.5, 1.0, 0), float(i))
            w.write_raw("/fix", M.NAV_SAT_FIX, b"\x00\x01\x00\x00\xff", i + 0.5)
    code, out, err = run(["info", path, "--json"], capsys)
    info = json.loads(out)
    assert code == 0 and info["gps"]["decoded"] == 3 and info["gps"]["messages"] == 6
    assert info["warnings"] == [{"key": "decode:/fix", "count": 3, "message": info["warnings"][0]["message"]}]
    assert caplog.text.count("/fix") == 1 and "Traceback" not in err


def test_unknown_types_are_ignored(tmp_path, capsys):
    from mcap.writer import Writer

    path = tmp_path / "custom.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start("ros2", "test")
        cid = w.register_channel("/acme", "cdr", w.register_schema("acme_msgs/msg/Thing", "ros2msg", b""))
        w.add_message(cid, 1, b"\x00\x01\x00\x00", 1)
        w.finish()
    code, out, _ = run(["info", path, "--json"], capsys)
    info = json.loads(out)
    assert code == 0 and info["topics"] == [{"name": "/acme", "type": "acme_msgs/msg/Thing", "count": 1,
                                             "rate_hz": 0.0, "role": None, "known": False}]



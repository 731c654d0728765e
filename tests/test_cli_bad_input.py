"""Bad input through the real CLI, for every command: a clear one-line error (exit 2 for bad
input, 1 for failures) or counted warnings with a correct partial result (exit 0); never a
traceback. Most cases use Typer's CliRunner on ``rowbag.cli.app``; a few run ``python -m rowbag``."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rowbag.cli import app
from rowbag.geo import latlon_to_utm
from rowbag.io import messages as M
from rowbag.io.mcap_writer import McapWriter
from rowbag.types import Pose2D
from tests.bags import T0, camera_tf, write_mcap
from tests.test_evaluate import ROW, drive

ERROR = "rowbag: error:"
WARNING = "rowbag: warning:"


# ------------------------------------------------------------------------------------ helpers


def cli(*args: object):
    return CliRunner().invoke(app, [str(a) for a in args])


def stderr_lines(res) -> list[str]:
    return [line for line in res.stderr.splitlines() if line.strip()]


def assert_error(res, match: str, code: int = 2) -> str:
    """Exit ``code`` and exactly one 'rowbag: error:' line on stderr matching ``match``."""
    out = res.output + res.stderr
    assert "Traceback" not in out, out
    assert res.exit_code == code, out
    errors = [line for line in stderr_lines(res) if line.startswith(ERROR)]
    assert len(errors) == 1, out
    assert re.search(match, errors[0]), errors[0]
    assert "internal error" not in errors[0], errors[0]
    return errors[0]


def assert_ok_with_warning(res, match: str) -> list[str]:
    out = res.output + res.stderr
    assert "Traceback" not in out and ERROR not in out, out
    assert res.exit_code == 0, out
    warnings = [line for line in stderr_lines(res) if line.startswith(WARNING)]
    assert any(re.search(match, w) for w in warnings), out
    return warnings


def python_m_rowbag(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rowbag", *map(str, args)], capture_output=True, text=True, timeout=120)


# ------------------------------------------------------------------------------------- inputs


def rover_bag(path: Path, n: int = 30, cloud=None, gps_status: int | None = None) -> Path:
    """A rover log of ``n`` frames 0.1 s apart: clouds (``cloud(i)`` gives the points), GPS, odom, tf."""
    msgs = [("/tf_static", M.TF_MESSAGE, M.tf_message(camera_tf(T0)), T0)]
    rng = np.random.default_rng(3)
    for i in range(n):
        t = T0 + 0.1 * i
        xyz = cloud(i) if cloud else rng.uniform(0.5, 4.0, (200, 3)).astype(np.float32)
        status = 2 if gps_status is None else gps_status
        msgs += [
            ("/points", M.POINTCLOUD2, M.point_cloud2(t, "camera_color_optical_frame", xyz), t + 0.001),
            ("/gps/fix", M.NAV_SAT_FIX, M.nav_sat_fix(t, "gps", 53.268 - 4e-6 * i, -0.524, 10.0, status, [0.01, 0.01, 0.04]), t + 0.002),
            ("/odom", M.ODOMETRY, M.odometry(t, "odom", "base_link", Pose2D(0.04 * i, 0.0, 0.0), 0.4, 0.0), t + 0.003),
        ]
    return write_mcap(path, sorted(msgs, key=lambda m: m[3]), chunk_size=4000)


def gps_bag(path: Path, t: np.ndarray, en: np.ndarray) -> Path:
    """``tests.test_evaluate.write_gps_bag``'s run, in small chunks (so that a cut keeps some)."""
    from rowbag.geo import utm_to_latlon

    ll = utm_to_latlon(en, ROW.zone)
    msgs = [("/gps/fix", M.NAV_SAT_FIX, M.nav_sat_fix(T0 + ti, "gps", ll[i, 0], ll[i, 1], 80.0, 0), T0 + ti)
            for i, ti in enumerate(t)]
    return write_mcap(path, msgs, chunk_size=4000)


def utm_row_near_rover() -> str:
    """A 16 m row through the rover's GPS track, as --utm-row text."""
    e, n = latlon_to_utm(np.array([53.268]), np.array([-0.524]), _zone())[0]
    return f"{e:.2f},{n + 1:.2f},{e:.2f},{n - 15:.2f}"


def _zone():
    from rowbag.geo import zone_for

    return zone_for(53.268, -0.524)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bad")
    (d / "not_a_bag").mkdir()
    (d / "random.mcap").write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    (d / "empty.mcap").write_bytes(b"")
    McapWriter(d / "no_messages.mcap").close()
    good = rover_bag(d / "good.mcap")
    data = good.read_bytes()
    (d / "truncated.mcap").write_bytes(data[: len(data) // 2])
    rover_bag(d / "nan_clouds.mcap", n=10, cloud=lambda i: np.full((300, 3), np.nan, np.float32))
    rover_bag(d / "no_fix.mcap", n=10, gps_status=-1)
    t, en, _ = drive(0.1, 0.02)
    gps = gps_bag(d / "gps_run.mcap", t, en)
    gdata = gps.read_bytes()
    (d / "gps_truncated.mcap").write_bytes(gdata[: int(len(gdata) * 0.6)])
    (d / "unknown_key.yaml").write_text("rows:\n  voxel_sise: 0.05\n")
    return {p.stem if p.suffix in (".mcap", ".yaml") else p.name: p for p in d.iterdir()} | {"dir": d}


def command_args(command: str, bag: Path, out: Path) -> list[object]:
    if command == "replay":
        return ["replay", bag, "-o", out, "--no-mcap"]
    if command == "evaluate":
        return ["evaluate", bag, "-o", out, "--utm-row", utm_row_near_rover(), "--no-plots"]
    if command == "viz":
        return ["viz", bag, "-o", out / "viz.rrd"]
    return ["info", bag]


# ---------------------------------------------------------------------------- unreadable bags

UNREADABLE = {
    "missing": "not found|no such file",
    "not_a_bag": "directory",
    "random": "not a bag: unrecognised content",
    "empty": r"empty \(0 bytes\)",
    "no_messages": "contains no messages",
}


@pytest.mark.parametrize("case", sorted(UNREADABLE))
@pytest.mark.parametrize("command", ["replay", "evaluate", "viz", "info"])
def test_unreadable_bag_is_one_line_input_error(inputs, tmp_path, command, case):
    bag = inputs["dir"] / "missing.mcap" if case == "missing" else inputs[case]
    assert_error(cli(*command_args(command, bag, tmp_path / "out")), UNREADABLE[case])


def test_python_m_rowbag_prints_one_line_and_exit_code(inputs, tmp_path):
    for args, match in ((["replay", inputs["dir"] / "missing.mcap", "-o", tmp_path], "bag not found"),
                        (["evaluate", inputs["random"], "-o", tmp_path, "--utm-row", "0,0,0,16"], "not a bag"),
                        (["info", inputs["empty"]], "empty")):
        proc = python_m_rowbag(*args)
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(ERROR) and match in lines[0], proc.stderr


# -------------------------------------------------------------------------- damaged but usable


def test_truncated_bag_replays_partially_with_a_warning(inputs, tmp_path):
    res = cli("replay", inputs["truncated"], "-o", tmp_path, "--no-mcap")
    assert_ok_with_warning(res, "truncated")
    summary = json.loads((tmp_path / "summary.json").read_text())
    with open(tmp_path / "frames.csv") as f:
        rows = list(csv.DictReader(f))
    assert 0 < len(rows) < 30 and summary["frames"] == len(rows)
    assert "truncated" in summary["warnings"]


def test_truncated_bag_through_python_m_rowbag_warns_on_stderr(inputs, tmp_path):
    proc = python_m_rowbag("info", inputs["truncated"], "--json")
    assert proc.returncode == 0 and "Traceback" not in proc.stderr
    assert any(line.startswith(WARNING) and "truncated" in line for line in proc.stderr.splitlines()), proc.stderr
    assert json.loads(proc.stdout)["truncated"] is True


def test_truncated_bag_evaluates_partially_with_a_warning(inputs, tmp_path):
    full, cut = tmp_path / "full", tmp_path / "cut"
    row = f"{ROW.start[0]},{ROW.start[1]},{ROW.end[0]},{ROW.end[1]}"
    assert cli("evaluate", inputs["gps_run"], "-o", full, "--utm-row", row, "--utm-zone", "30N", "--no-plots").exit_code == 0
    res = cli("evaluate", inputs["gps_truncated"], "-o", cut, "--utm-row", row, "--utm-zone", "30N", "--no-plots")
    assert_ok_with_warning(res, "truncated")
    a = json.loads((full / "report.json").read_text())["runs"][0]
    b = json.loads((cut / "report.json").read_text())["runs"][0]
    assert 0 < b["fixes"]["total"] < a["fixes"]["total"]


def test_truncated_bag_visualises_partially_with_a_warning(inputs, tmp_path):
    res = cli("viz", inputs["truncated"], "-o", tmp_path / "v.rrd")
    assert_ok_with_warning(res, "truncated")
    assert (tmp_path / "v.rrd").stat().st_size > 0
    n = int(re.search(r": (\d+) frames", res.stderr).group(1))
    assert 0 < n < 30


def test_all_nan_clouds_replay_as_empty_frames(inputs, tmp_path):
    res = cli("replay", inputs["nan_clouds"], "-o", tmp_path, "--no-mcap")
    assert res.exit_code == 0 and "Traceback" not in res.output + res.stderr, res.stderr
    with open(tmp_path / "frames.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 10 and {r["row_status"] for r in rows} == {"empty"}


def test_gps_without_any_valid_fix_is_a_clear_input_error(inputs, tmp_path):
    res = cli("evaluate", inputs["no_fix"], "-o", tmp_path, "--utm-row", utm_row_near_rover(), "--no-plots")
    assert_error(res, "no valid (GPS )?fix|without a valid fix")


# ------------------------------------------------------------------------------- bad options


@pytest.mark.parametrize("flags,match", [
    (["--utm-row", "1,2,3"], "4 comma-separated numbers"),
    (["--utm-row", "665100,5904960,abc,5904944"], "comma-separated numbers|finite"),
    (["--utm-row", "665100,5904960,665100,5904960"], "equal"),
    (["--utm-zone", "99Q"], "invalid UTM zone"),
    (["--utm-zone", "garbage"], "invalid UTM zone"),
    ([], "give the rows exactly once"),
    (["--lane", "middle"], "--lane must be one of center, right, left"),
    (["--row-width", "-1"], "--row-width must be > 0"),
])
def test_evaluate_bad_row_options(inputs, tmp_path, flags, match):
    if not any(f in flags for f in ("--utm-row",)) and flags != []:
        flags = ["--utm-row", "665100,5904960,665100,5904944", *flags]
    assert_error(cli("evaluate", inputs["gps_run"], "-o", tmp_path, "--no-plots", *flags), match)


@pytest.mark.parametrize("command", ["replay", "viz"])
@pytest.mark.parametrize("window,match", [
    (["--start", "5", "--end", "1"], "must be after --start"),
    (["--start", "2", "--end", "2"], "must be after --start"),
    (["--start", "-1"], "--start must be >= 0"),
])
def test_bad_time_window(inputs, tmp_path, command, window, match):
    assert_error(cli(*command_args(command, inputs["good"], tmp_path), *window), match)


def test_window_beyond_the_bag_end_is_an_input_error(inputs, tmp_path):
    res = cli("replay", inputs["good"], "-o", tmp_path, "--no-mcap", "--start", "1000")
    assert_error(res, "no cloud frame could be replayed in the selected time range")


@pytest.mark.parametrize("command", ["replay", "evaluate", "viz", "info", "config", "simulate", "bench"])
def test_config_with_unknown_key(inputs, tmp_path, command):
    cfg = inputs["unknown_key"]
    args = {
        "replay": command_args("replay", inputs["good"], tmp_path),
        "evaluate": command_args("evaluate", inputs["good"], tmp_path),
        "viz": command_args("viz", inputs["good"], tmp_path),
        "info": ["info", inputs["good"]],
        "config": ["config"],
        "simulate": ["simulate", "-o", tmp_path / "s.mcap", "--duration", "1"],
        "bench": ["bench", "-o", tmp_path / "b", "--reduced"],
    }[command]
    assert_error(cli(*args, "--config", cfg), r"unknown config key 'rows\.voxel_sise'")


@pytest.mark.parametrize("command,flag", [
    ("replay", "--cloud-topic"), ("replay", "--odom-topic"), ("viz", "--cloud-topic"),
    ("evaluate", "--gps-topic"), ("evaluate", "--odom-topic"), ("info", "--rgb-topic"),
])
def test_topic_override_the_bag_does_not_have(inputs, tmp_path, command, flag):
    res = cli(*command_args(command, inputs["good"], tmp_path), flag, "/nope")
    line = assert_error(res, f"{flag} /nope: bag has no such topic")
    assert "/points" in line  # the bag's topics are listed


def test_topic_override_of_the_wrong_type(inputs, tmp_path):
    assert_error(cli("replay", inputs["good"], "-o", tmp_path, "--cloud-topic", "/odom"), "--cloud-topic /odom is")


def test_regress_on_a_directory_without_expectations(inputs, tmp_path):
    (tmp_path / "a.mcap").write_bytes(inputs["good"].read_bytes())
    assert_error(cli("regress", tmp_path), "expectation")
    assert_error(cli("regress", tmp_path / "nope"), "not a directory")


@pytest.mark.parametrize("args,match", [
    (["replay"], r"Missing argument 'BAG'\. \(see 'rowbag replay -h'\)"),
    (["replay", "x.mcap"], "Missing option '--out'"),
    (["nonsense-command"], r"No such command 'nonsense-command'\. \(see 'rowbag -h'\)"),
    (["replay", "x.mcap", "-o", "out", "--jobs", "-3"], "Invalid value for '--jobs'"),
    (["replay", "x.mcap", "-o", "out", "--start", "soon"], "Invalid value for '--start'"),
    (["replay", "x.mcap", "-o", "out", "--stat", "3"], "No such option: --stat"),
    (["bench", "-o", "out", "--seeds", "0"], "Invalid value for '--seeds'"),
])
def test_usage_errors_are_one_line_and_exit_2(args, match):
    assert_error(cli(*args), match)


def test_no_arguments_shows_the_help():
    res = cli()
    assert res.exit_code == 2 and "Usage: rowbag" in res.output + res.stderr and ERROR not in res.stderr


def test_unwritable_output_is_a_one_line_failure(inputs, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = cli("replay", inputs["good"], "-o", blocker / "out", "--no-mcap")
    assert_error(res, "Not a directory|File exists", code=1)


def test_malformed_and_odd_layout_clouds_are_counted_and_replayed(tmp_path):
    """Every third cloud's data is shorter than its layout says (skipped, counted, warned once);
    the others use Velodyne's padded mixed-type layout with a NaN point (replayed)."""
    from tests.bags import velodyne_cloud

    msgs = [("/tf_static", M.TF_MESSAGE, M.tf_message(camera_tf(T0)), T0)]
    for i in range(9):
        t = T0 + 0.1 * i
        cloud, _ = velodyne_cloud(t, n=200, seed=i)
        if i % 3 == 0:
            cloud.data = cloud.data[: len(cloud.data) // 2]
        msgs.append(("/velodyne_points", M.POINTCLOUD2, cloud, t + 0.001))
    bag = write_mcap(tmp_path / "velodyne.mcap", msgs)
    res = cli("replay", bag, "-o", tmp_path / "out", "--no-mcap")
    warnings = assert_ok_with_warning(res, "/velodyne_points")
    assert len([w for w in warnings if "/velodyne_points" in w]) == 1  # warned once, counted thereafter
    assert any("frame 'velodyne' is not connected to base_link" in w for w in warnings)  # no TF: fallback named
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["frames"] == 6
    # 200 random points per cloud are no row: the mission never starts, and says so
    assert summary["warnings"] == {"mission: never started": 1, "replay:/velodyne_points": 3, "tf:velodyne": 6}, \
        summary["warnings"]


@pytest.mark.parametrize("args,match", [
    (["info", "{good}", "--require", "lidar"], "--require lidar: unknown role"),
    (["info", "{no_fix}", "--require", "rgb"], "bag has no rgb topic"),
    (["evaluate", "{gps_run}", "-o", "{tmp}", "--row-file", "{tmp}/nope.geojson"], "row file not found"),
    (["evaluate", "{gps_run}", "-o", "{tmp}", "--utm-row", "0,0,0,16", "--replay", "{tmp}/a", "--replay", "{tmp}/b"],
     "--replay given 2 directories for 1 bags"),
    (["evaluate", "{gps_run}", "-o", "{tmp}", "--utm-row", "0,0,0,16", "--replay", "{tmp}"], "replay output not found"),
    (["viz", "{good}"], "give -o FILE.rrd and/or --spawn"),
    (["bench", "-o", "{tmp}/b", "--worlds", "mars"], "--worlds: unknown 'mars'"),
    (["bench", "-o", "{tmp}/b", "--sensors", "kinect"], "--sensors: unknown 'kinect'"),
    (["bench", "-o", "{tmp}/b", "--vines", "{tmp}/vines.csv"], "vines CSV not found"),
    (["simulate", "-o", "{tmp}/s.txt", "--duration", "1"], "--out must end in .mcap"),
    (["simulate", "-o", "{tmp}/no/s.mcap", "--duration", "1"], "output directory does not exist"),
    (["config", "--config", "{tmp}/none.yaml"], "config file not found"),
])
def test_other_bad_options(inputs, tmp_path, args, match):
    values = {k: str(v) for k, v in inputs.items()} | {"tmp": str(tmp_path)}
    assert_error(cli(*[a.format(**values) for a in args]), match)


def test_config_file_that_is_not_yaml(tmp_path, inputs):
    bad = tmp_path / "bad.yaml"
    bad.write_text("rows: [unclosed\n")
    assert_error(cli("replay", inputs["good"], "-o", tmp_path, "-c", bad), "not valid YAML")


def test_regress_with_a_corrupt_expectation_file(inputs, tmp_path):
    (tmp_path / "a.mcap").write_bytes(inputs["good"].read_bytes())
    (tmp_path / "a.expected.json").write_text("{not json")
    assert_error(cli("regress", tmp_path, "-j", "1"), "not a readable expectation file")


def test_a_flipped_byte_in_a_compressed_chunk_skips_that_chunk_only(inputs, tmp_path):
    """zstd has no checksum of its own: the chunk CRC must catch a flipped byte (else the replay
    would run on wrong coordinates); the damaged chunk is skipped, the rest of the bag replayed."""
    from mcap.reader import SeekingReader

    good = inputs["good"]
    with open(good, "rb") as f:
        chunks = SeekingReader(f).get_summary().chunk_indexes
    assert len(chunks) > 4 and {c.compression for c in chunks} == {"zstd"}
    victim = chunks[len(chunks) // 2]
    data = bytearray(good.read_bytes())
    data[victim.chunk_start_offset + victim.chunk_length // 2] ^= 0x01
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    full = cli("replay", good, "-o", tmp_path / "full", "--no-mcap")
    res = cli("replay", bad, "-o", tmp_path / "bad", "--no-mcap")
    assert full.exit_code == 0
    assert_ok_with_warning(res, "skipped a damaged chunk")
    rows = {}
    for name in ("full", "bad"):
        with open(tmp_path / name / "frames.csv") as f:
            rows[name] = list(csv.DictReader(f))
    assert 0 < len(rows["bad"]) < len(rows["full"])
    assert rows["bad"][-1]["t"] == rows["full"][-1]["t"]  # reading went on after the damage
    kept = {r["t"] for r in rows["bad"]}
    assert [r for r in rows["full"] if r["t"] in kept][0]["t"] == rows["bad"][0]["t"]
    info = json.loads(cli("info", bad, "--json").stdout)
    assert {w["key"] for w in info["warnings"]} >= {"corrupt"}


def test_one_bad_bag_among_several_fails_the_run_but_replays_the_others(inputs, tmp_path):
    d = tmp_path / "bags"
    d.mkdir()
    (d / "a_good.mcap").write_bytes(inputs["good"].read_bytes())
    (d / "b_random.mcap").write_bytes(inputs["random"].read_bytes())
    res = cli("replay", d, "-o", tmp_path / "out", "-j", "1", "--no-mcap")
    assert_error(res, "1 of 2 bags failed: b_random.mcap", code=1)
    assert any(line.startswith("b_random.mcap: error:") and "not a bag" in line for line in stderr_lines(res))
    assert json.loads((tmp_path / "out" / "a_good" / "summary.json").read_text())["frames"] == 30


def test_replay_summary_line_counts_the_warnings(inputs, tmp_path):
    res = cli("replay", inputs["truncated"], "-o", tmp_path, "--no-mcap")
    assert re.search(r"truncated\.mcap: \d+ frames .*; warnings: .*truncated 1", res.stderr), res.stderr


def test_fixes_with_nan_positions_are_left_out_and_counted(tmp_path):
    msgs = [("/gps/fix", M.NAV_SAT_FIX, M.nav_sat_fix(T0 + i, "gps", np.nan if i % 2 else 53.268 - 1e-5 * i, -0.524,
                                                       10.0, 2, [0.01, 0.01, 0.04]), T0 + i) for i in range(10)]
    bag = write_mcap(tmp_path / "nanfix.mcap", msgs)
    res = cli("evaluate", bag, "-o", tmp_path / "ev", "--row-latlon", "53.268,-0.524,53.2679,-0.524", "--no-plots")
    assert_ok_with_warning(res, "left out 0 undecodable messages and 5 fixes with non-finite coordinates")
    run = json.loads((tmp_path / "ev" / "report.json").read_text())["runs"][0]
    assert run["fixes"]["valid"] == 5 and run["fixes"]["rejected_other"] == 5
    res = cli("info", bag, "--json")
    assert_ok_with_warning(res, "non-finite latitude/longitude")
    gps = json.loads(res.stdout)["gps"]
    assert gps["decoded"] == 5 and gps["status_counts"]["gbas_fix"] == 5
    table = cli("info", bag)
    assert "warnings: position:/gps/fix 5" in table.stdout

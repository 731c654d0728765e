"""rowbag evaluate: metrics on synthetic GPS tracks with known lateral error, report schema and
table, and the command end to end on small MCAP bags."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rowbag.config import Config
from rowbag.evaluate import Series, build_report, evaluate_track, gps_track, report_markdown
from rowbag.geo import RowLine, UtmZone, lane_offset, utm_to_latlon
from rowbag.types import GpsFix
from tests.conftest import validate_against

ZONE = UtmZone(30, True)
BEARING = math.radians(170.0)  # Riseholme rows
DIR = np.array([math.sin(BEARING), math.cos(BEARING)])  # east, north
LEFT = np.array([-DIR[1], DIR[0]])
START = np.array([665100.0, 5904960.0])
ROW = RowLine.straight(tuple(START), tuple(START + 16.0 * DIR), ZONE)


def drive(offset: float, noise: float, v: float = 0.4, rate: float = 10.0, seed: int = 0):
    """A run: 3 s standing before the row, then through it at ``v`` with a lateral ``offset``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 3.0 + 18.0 / v, 1.0 / rate)
    s = np.where(t < 3.0, -1.0, -1.0 + v * (t - 3.0))
    lat_true = offset + 0.05 * np.sin(0.5 * s)
    en = START + np.outer(s, DIR) + np.outer(lat_true, LEFT) + rng.normal(0.0, noise, (t.size, 2))
    return t, en, lat_true


def test_mae_matches_ground_truth_within_gps_noise():
    t, en, truth = drive(0.10, 0.02)
    out = evaluate_track(t, en, ROW, 0.0, None, Config())
    inw = out["series"]["in_window"]
    m = out["metrics"]
    gt = float(np.mean(np.abs(truth[inw])))
    assert abs(m["mae"] - gt) < 0.02  # within the simulated GPS noise
    assert m["mse"] == pytest.approx(np.mean(out["series"]["error"][inw] ** 2))
    assert m["clearance_time_s"] == pytest.approx(16.0 / 0.4, abs=0.5)
    assert m["v_avg"] == pytest.approx(0.4, abs=0.01)
    assert abs(m["cum_heading_avg"]) < 0.02 and m["heading_std"] < 0.1
    assert out["sources"] == {"v_avg": "gps", "w_std": "gps"}


def test_right_lane_and_odometry_sources():
    cfg = Config().replace(evaluate={"lane": "right", "row_width": 2.5})
    centre = lane_offset("right", 2.5, cfg.rows.safety_margin)
    assert centre == pytest.approx(-0.475)  # (W/2 - R_m)/2 right of the row centre
    t, en, truth = drive(centre, 0.0)  # exactly on the right lane's centre (plus the sine)
    odom = Series(t, np.full(t.size, 0.39), 0.02 * np.sin(t))
    out = evaluate_track(t, en, ROW, centre, odom, cfg)
    assert out["metrics"]["mae"] < 0.05
    assert out["metrics"]["v_avg"] == pytest.approx(0.39)
    assert out["metrics"]["w_std"] == pytest.approx(0.02 / math.sqrt(2), rel=0.1)
    assert out["sources"]["w_std"] == "odometry"


def test_never_in_row_gives_null_metrics():
    t, en, _ = drive(0.0, 0.0)
    en = en + 100.0 * DIR * 10  # far beyond the row end
    out = evaluate_track(t, en, ROW, 0.0, None, Config())
    assert out["window"] is None and all(v is None for v in out["metrics"].values())


def test_gps_track_rejects_invalid_fixes():
    fixes = [GpsFix(1.0, 53.0, -0.5, 0.0, 0), GpsFix(0.5, 53.0, -0.5, 0.0, -1), GpsFix(2.0, math.nan, 0.0, 0.0, 2),
             GpsFix(2.0, 53.1, -0.5, 0.0, 2), GpsFix(2.0, 53.2, -0.5, 0.0, 2)]
    tr = gps_track(fixes, 0.0, 0)
    assert (tr.total, tr.rejected_status, tr.rejected_other, tr.t.size) == (5, 1, 2, 2)
    np.testing.assert_allclose(tr.t, [1.0, 2.0])
    canopy = GpsFix(3.0, 53.0, -0.5, 0.0, 0, (0.36, 0, 0, 0, 0.36, 0, 0, 0, 1.0))  # 0.6 m std under foliage
    tr = gps_track(fixes[:1] + [canopy], 0.0, 0, max_sigma=0.1)
    assert (tr.rejected_sigma, tr.t.size) == (1, 1)
    assert gps_track(fixes[:1] + [canopy], 0.0, 0).t.size == 2  # 0 = keep every fix


def _run(name: str, offset: float, seed: int) -> dict:
    t, en, _ = drive(offset, 0.02, seed=seed)
    out = evaluate_track(t, en, ROW, 0.0, None, Config())
    n = int(t.size)
    return {"bag": name, "format": "mcap-ros2", "start_time": 0.0, "duration_s": float(t[-1]), "gps_topic": "/fix",
            "odom_topic": None, "decode_failures": 0, "zone": "30N",
            "pass": {"index": 1, "row": "row", "direction": "forward", "row_fitted": False, "t_first": 0.0,
                     "t_last": float(t[-1])},
            "fixes": {"total": n, "valid": n, "rejected_status": 0, "rejected_sigma": 0, "rejected_other": 0,
                      "used": out["fixes_used"]},
            "window": out["window"], "metrics": out["metrics"], "sources": out["sources"], "commands": None}


def test_report_schema_and_thesis_table():
    rep = build_report([_run("a.mcap", 0.1, 1), _run("b.mcap", 0.2, 2)], ROW, Config())
    validate_against(rep, "report.schema.json")
    assert rep["rows"][0]["bearing_deg"] == pytest.approx(170.0)
    assert rep["aggregate"]["mae"]["n"] == 2
    assert rep["aggregate"]["mae"]["mean"] == pytest.approx(0.15, abs=0.02)
    md = report_markdown(rep)
    lines = md.splitlines()
    assert lines[0].startswith("| Bag | Pass | Row | Position | Clearance time [s] | Cum. γ_avg [rad]")
    assert "MAE [m]" in lines[0] and "MSE [m²]" in lines[0]
    assert lines[-1].startswith("- b.mcap") or "mean ± std (2 runs)" in md
    agg_line = next(x for x in lines if x.startswith("| mean ± std"))
    assert agg_line.count("±") == 7 + 1  # the label plus one per metric column
    assert any(x.startswith("| total (2 runs)") for x in lines)


# ------------------------------------------------------------------------ end to end on bags


def write_gps_bag(path: Path, t, en, status=None, odom: bool = True, gps: bool = True, t0: float = 1.7e9) -> Path:
    from rowbag.io import messages as m
    from rowbag.io.mcap_writer import McapWriter
    from rowbag.types import Pose2D

    latlon = utm_to_latlon(en, ZONE)
    status = np.zeros(t.size, int) if status is None else status
    with McapWriter(path) as w:
        for i, ti in enumerate(t):
            if gps:
                w.write("/gps/fix", m.NAV_SAT_FIX, m.nav_sat_fix(t0 + ti, "gps", latlon[i, 0], latlon[i, 1], 80.0, int(status[i])), t0 + ti)
            if odom:
                w.write("/odom", m.ODOMETRY, m.odometry(t0 + ti, "odom", "base_link", Pose2D(0.0, 0.0, 0.0), 0.4, 0.01), t0 + ti)
    return path


def rowbag_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rowbag", *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def gps_bags(tmp_path_factory):
    pytest.importorskip("rowbag.io.roles")
    d = tmp_path_factory.mktemp("gpsbags")
    bags = []
    for seed, off in ((3, 0.1), (4, 0.15)):
        t, en, _ = drive(off, 0.02, seed=seed)
        status = np.zeros(t.size, int)
        status[::10] = -1  # every tenth fix without a fix
        bags.append(write_gps_bag(d / f"run{seed}.mcap", t, en, status))
    return bags


def test_evaluate_command_end_to_end(gps_bags, tmp_path):
    e1, n1 = ROW.start
    e2, n2 = ROW.end
    out = tmp_path / "eval"
    r = rowbag_cli("evaluate", *map(str, gps_bags), "--utm-row", f"{e1},{n1},{e2},{n2}", "-o", str(out))
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    validate_against(rep, "report.schema.json")
    assert [run["zone"] for run in rep["runs"]] == ["30N", "30N"]
    f = rep["runs"][0]["fixes"]
    assert f["rejected_status"] == math.ceil(f["total"] / 10)
    assert rep["runs"][0]["sources"]["v_avg"] == "odometry"
    assert rep["runs"][0]["metrics"]["mae"] == pytest.approx(0.1, abs=0.03)
    assert "mean ± std (2 runs)" in (out / "report.md").read_text()
    for png in ("track_utm.png", "lateral_error.png", "commands.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # deterministic: a second run writes byte-identical files
    out2 = tmp_path / "eval2"
    assert rowbag_cli("evaluate", *map(str, gps_bags), "--utm-row", f"{e1},{n1},{e2},{n2}", "-o", str(out2)).returncode == 0
    for name in ("report.json", "report.md", "track_utm.png"):
        assert (out / name).read_bytes() == (out2 / name).read_bytes(), name


def test_evaluate_bad_input(gps_bags, tmp_path):
    r = rowbag_cli("evaluate", str(gps_bags[0]), "--utm-row", "1,2,3", "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "--utm-row must be 4 comma-separated numbers" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    r = rowbag_cli("evaluate", str(gps_bags[0]), "--utm-row", "5,5,5,5", "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "equal" in r.stderr
    t, en, _ = drive(0.0, 0.0)
    nogps = write_gps_bag(tmp_path / "nogps.mcap", t[:20], en[:20], gps=False)
    r = rowbag_cli("evaluate", str(nogps), "--utm-row", "1,2,3,4", "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "no GPS" in r.stderr and "/odom" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------- on a simulated run


def test_mae_on_simulated_run_matches_ground_truth(tmp_path):
    """The scripted driver keeps 0.2 m left of the lane centre; evaluate's MAE from the noisy GPS
    agrees with the true lateral error of the rover within the simulated GPS noise."""
    from rowbag.sim.simulate import SimOptions, simulate

    cfg = Config().replace(sim={"offset_amplitude": 0.0})
    res = simulate(SimOptions(world="straight", sensor="d435", duration=30.0, offset=0.2, image_mode="cloud",
                              targets=0, sensor_rate=1.0), cfg, tmp_path / "sim.mcap")
    truth = json.loads(res.truth.read_text())
    lane = next(ln for ln in truth["lanes"] if ln["name"] == truth["drive_lane"])
    (e1, n1), (e2, n2) = lane["utm"][0], lane["utm"][-1]
    from rowbag.replay import replay_bag

    replay_bag(res.mcap, tmp_path / "replay", Config(), progress=False, mcap=False)
    out = tmp_path / "eval"
    r = rowbag_cli("evaluate", str(res.mcap), "--utm-row", f"{e1},{n1},{e2},{n2}", "-o", str(out),
                   "--replay", str(tmp_path / "replay"))
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    validate_against(rep, "report.schema.json")
    run = rep["runs"][0]
    assert run["commands"]["w"]["vs_odom"]["n"] >= 25 and run["commands"]["v"]["vs_recorded_cmd"]["mae"] is not None
    assert (out / "commands.png").is_file()
    assert run["zone"] == truth["geo_origin"]["utm_zone"]
    row = RowLine.straight((e1, n1), (e2, n2), UtmZone.parse(run["zone"]))
    p = truth["poses"]
    t = np.asarray(p["t"]) - truth["start_time"]
    inw = (t >= run["window"]["t_start"]) & (t <= run["window"]["t_end"])
    _, lateral = row.project(np.column_stack([p["easting"], p["northing"]])[inw])
    gt_mae = float(np.mean(np.abs(lateral)))
    sigma = float(np.std(np.hypot(truth["gps"]["error_east"], truth["gps"]["error_north"])))
    assert gt_mae == pytest.approx(0.2, abs=0.05)
    assert abs(run["metrics"]["mae"] - gt_mae) <= max(sigma, 0.01)
    assert run["metrics"]["v_avg"] > 0.2 and run["sources"]["v_avg"] == "odometry"

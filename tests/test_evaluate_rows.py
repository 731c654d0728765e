"""rowbag evaluate on real vineyard geometry: polyline rows, vine surveys with several passes, the
LFuji RTK track split into its passes, the per-fix table, --replay lists and the refusals of
inputs that do not fit together (wrong zone, a row far away, a replay of another bag)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from rowbag.config import Config
from rowbag.geo import RowLine, UtmZone, load_row_file, utm_to_latlon
from rowbag.metrics import tracking_stats
from tests.conftest import SHARED, validate_against
from tests.test_evaluate import ROW, drive, rowbag_cli, write_gps_bag

ZONE = UtmZone(30, True)
ORIGIN = np.array([665100.0, 5904960.0])


def arc(radius: float = 20.0, n: int = 33, sweep: float = 0.8) -> np.ndarray:
    """A curved row: ``n`` vertices on a circle arc of ``radius`` m turning left by ``sweep`` rad."""
    phi = np.linspace(0.0, sweep, n)
    return ORIGIN + np.column_stack([radius * np.sin(phi), radius * (1.0 - np.cos(phi))])


def brute_force(points: np.ndarray, line: np.ndarray, per_segment: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Distance to a densely sampled polyline and the arc length of the nearest sample."""
    seg = np.diff(line, axis=0)
    u = np.linspace(0.0, 1.0, per_segment)
    dense = np.concatenate([line[i] + u[:, None] * seg[i] for i in range(len(seg))])
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(dense, axis=0).T))])
    d = np.hypot(points[:, None, 0] - dense[None, :, 0], points[:, None, 1] - dense[None, :, 1])
    k = np.argmin(d, axis=1)
    return d[np.arange(len(points)), k], cum[k]


def test_curved_row_lateral_error_is_the_polyline_distance():
    line = arc()
    row = RowLine(tuple(map(tuple, line)), ZONE)
    rng = np.random.default_rng(1)
    s = rng.uniform(0.5, row.length - 0.5, 60)
    # points at known offsets from the true circle (not from the polyline): compare with brute force
    phi = s / 20.0
    off = rng.uniform(-1.0, 1.0, s.size)
    pts = ORIGIN + np.column_stack([(20.0 - off) * np.sin(phi), 20.0 - (20.0 - off) * np.cos(phi)])
    along, lateral = row.project(pts)
    dist, station = brute_force(pts, line)
    np.testing.assert_allclose(np.abs(lateral), dist, atol=1e-3)
    np.testing.assert_allclose(along, station, atol=2e-3)
    assert np.all(np.sign(lateral) == np.sign(off))  # left of a left-turning arc is towards its centre
    chord = RowLine.straight(tuple(line[0]), tuple(line[-1]), ZONE)
    assert np.mean(np.abs(chord.project(pts)[1] - off)) > 0.5  # the chord is metres off: the old behaviour
    # a lane along the local normal: every segment of the mitred offset polyline is 0.5 m right
    right = row.offset(-0.5).points
    np.testing.assert_allclose(row.project((right[1:] + right[:-1]) / 2.0)[1], -0.5, atol=1e-9)


def test_row_file_geojson_every_vertex_and_csv(tmp_path):
    line = arc()
    latlon = utm_to_latlon(line, ZONE)
    geo = {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[lon, lat] for lat, lon in latlon]}}
    (tmp_path / "row.geojson").write_text(json.dumps(geo))
    g = load_row_file(tmp_path / "row.geojson", ZONE)
    assert len(g.vertices) == 33
    np.testing.assert_allclose(g.points, line, atol=1e-6)
    multi = {"type": "MultiLineString", "coordinates": [[[lon, lat] for lat, lon in latlon[:17]],
                                                        [[lon, lat] for lat, lon in latlon[17:]]]}
    (tmp_path / "multi.geojson").write_text(json.dumps(multi))
    np.testing.assert_allclose(load_row_file(tmp_path / "multi.geojson", ZONE).points, line, atol=1e-6)
    with (tmp_path / "row.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["name", "Latitude", "Longitude"])
        w.writerows([f"v{i}", f"{lat:.10f}", f"{lon:.10f}"] for i, (lat, lon) in enumerate(latlon))
    np.testing.assert_allclose(load_row_file(tmp_path / "row.csv", ZONE).points, line, atol=1e-4)
    (tmp_path / "utm.csv").write_text("easting,northing\n" + "\n".join(f"{e},{n}" for e, n in line))
    np.testing.assert_allclose(load_row_file(tmp_path / "utm.csv", ZONE).points, line)
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(Exception, match="lat,lon or easting,northing"):
        load_row_file(tmp_path / "bad.csv", ZONE)


def test_lag_only_where_the_correlation_is_meaningful():
    t = np.arange(0.0, 60.0, 0.1)
    c = np.sin(0.5 * t)
    delayed = np.sin(0.5 * (t - 0.4))
    s = tracking_stats(t, c, delayed, 2.0, 0.5)
    assert s.lag_s == pytest.approx(0.4, abs=0.11) and s.lag_correlation > 0.9
    noise = np.random.default_rng(0).normal(size=t.size)
    s = tracking_stats(t, c, noise, 2.0, 0.5)
    assert s.lag_s is None and s.lag_correlation < 0.5


# ------------------------------------------------------------------- vines: two passes, two gaps


def write_vines(path: Path, rows: int = 3, spacing: float = 2.5, length: float = 20.0) -> list[np.ndarray]:
    """Straight vine rows along north at ``spacing`` m, a vine every 1.5 m; returns each row's x."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["Vine ID", "Latitude", "Longitude", "Vine Row", "Variety"])
        for r in range(rows):
            ys = np.arange(0.0, length + 1e-9, 1.5)
            en = ORIGIN + np.column_stack([np.full(ys.size, r * spacing), ys])
            for k, (lat, lon) in enumerate(utm_to_latlon(en, ZONE)):
                w.writerow([f"R{r + 1}V{k + 1}", f"{lat:.9f}", f"{lon:.9f}", f"row_{r + 1}", "Pinot"])
    return [ORIGIN[0] + r * spacing for r in range(rows)]


def two_gap_drive(offsets=(0.1, -0.15), v: float = 0.4, rate: float = 5.0):
    """North through gap 1 at x = 1.25 + offsets[0], a headland U-turn, south through gap 2 at
    x = 3.75 + offsets[1] (left of a southward drive is east: lateral error = -offset)."""
    seg = []
    y1 = np.arange(-2.0, 22.0, v / rate)
    seg.append(np.column_stack([np.full(y1.size, 1.25 + offsets[0]), y1]))
    phi = np.linspace(math.pi, 0.0, 40)
    cx = (1.25 + offsets[0] + 3.75 + offsets[1]) / 2.0
    rad = (3.75 + offsets[1] - 1.25 - offsets[0]) / 2.0
    seg.append(np.column_stack([cx + rad * np.cos(phi), 22.0 + rad * np.sin(phi)]))
    y2 = np.arange(22.0, -2.0, -v / rate)
    seg.append(np.column_stack([np.full(y2.size, 3.75 + offsets[1]), y2]))
    xy = np.concatenate(seg)
    t = np.arange(len(xy)) / rate
    return t, ORIGIN + xy


def test_vines_two_passes_in_two_gaps_give_two_rows(tmp_path):
    write_vines(tmp_path / "vines.csv")
    t, en = two_gap_drive()
    bag = write_gps_bag(tmp_path / "run.mcap", t, en, odom=False)
    out = tmp_path / "eval"
    r = rowbag_cli("evaluate", str(bag), "--vines", str(tmp_path / "vines.csv"), "-o", str(out), "--no-plots")
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    validate_against(rep, "report.schema.json")
    runs = rep["runs"]
    assert [(x["pass"]["row"], x["pass"]["direction"]) for x in runs] == [("row_1|row_2", "forward"), ("row_2|row_3", "reverse")]
    assert runs[0]["metrics"]["mae"] == pytest.approx(0.10, abs=0.01)
    assert runs[1]["metrics"]["mae"] == pytest.approx(0.15, abs=0.01)
    assert runs[0]["metrics"]["clearance_time_s"] == pytest.approx(19.5 / 0.4, abs=0.5)  # first to last vine
    assert rep["total"]["mae"] == pytest.approx(0.125, abs=0.01)
    md = (out / "report.md").read_text()
    assert "| run.mcap | 2 | row_2|row_3 (reverse) |" in md and "| total (2 runs)" in md
    # the per-fix table: every fix, its pass and signed error (left of the direction of travel +)
    with (out / "fixes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == t.size
    south = [float(x["lateral_error"]) for x in rows if x["pass"] == "2" and x["in_window"] == "1"]
    assert np.median(south) == pytest.approx(-0.15, abs=0.01)  # 0.15 m west of the centre: right of a southward drive
    import pyarrow.parquet as pq

    table = pq.read_table(out / "fixes.parquet")
    assert table.num_rows == t.size and {"station", "lateral_error", "heading_error", "fix_status", "lane"} <= set(table.column_names)
    # a track nowhere near the vineyard: one line, exit 2, says how far
    far = write_gps_bag(tmp_path / "far.mcap", t, en + 500.0, odom=False)
    r = rowbag_cli("evaluate", str(far), "--vines", str(tmp_path / "vines.csv"), "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "closest fix" in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.skipif(not (SHARED / "field" / "riseholme" / "vines_latlon.csv").is_file(), reason="needs ../shared")
def test_vines_on_a_simulated_riseholme_run(tmp_path):
    """The gap evaluate finds from the survey is the lane the simulator drove; its MAE agrees with
    the one against the simulator's true lane line."""
    from rowbag.sim.simulate import SimOptions, simulate

    vines = SHARED / "field" / "riseholme" / "vines_latlon.csv"
    res = simulate(SimOptions(world="riseholme", vines=vines, sensor="vlp16", duration=32.0, image_mode="cloud",
                              targets=0, sensor_rate=1.0), Config(), tmp_path / "rh.mcap")
    truth = json.loads(res.truth.read_text())
    lane = next(ln for ln in truth["lanes"] if ln["name"] == truth["drive_lane"])
    out = tmp_path / "eval"
    r = rowbag_cli("evaluate", str(res.mcap), "--vines", str(vines), "-o", str(out), "--no-plots")
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    (run,) = rep["runs"]
    k = int(lane["name"].split("_")[1])
    assert run["pass"]["row"] == f"row_{k}|row_{k + 1}"
    (e1, n1), (e2, n2) = lane["utm"][0], lane["utm"][-1]
    r = rowbag_cli("evaluate", str(res.mcap), "--utm-row", f"{e1},{n1},{e2},{n2}", "-o", str(tmp_path / "e2"), "--no-plots")
    ref = json.loads((tmp_path / "e2" / "report.json").read_text())["runs"][0]["metrics"]["mae"]
    assert run["metrics"]["mae"] == pytest.approx(ref, abs=0.05)


LFUJI = SHARED / "field" / "lfuji" / "lfuji_gnss_track.txt"


@pytest.mark.skipif(not LFUJI.is_file(), reason="needs ../shared")
def test_lfuji_track_splits_into_its_passes(tmp_path):
    """The real RTK track: four rows driven up and back (≈ 90 m, 3-4 m apart) → 8 passes in 4 gaps."""
    out = tmp_path / "lfuji"
    r = rowbag_cli("evaluate", "--track", str(LFUJI), "--utm-zone", "31N", "--rows-from-track", "-o", str(out), "--no-plots")
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    validate_against(rep, "report.schema.json")
    runs = rep["runs"]
    assert len(runs) == 8
    assert [x["pass"]["direction"] for x in runs] == ["reverse", "forward"] * 4
    assert len({x["pass"]["row"] for x in runs}) == 4
    assert all(80.0 < row["length_m"] < 95.0 for row in rep["rows"])
    assert all(x["metrics"]["mae"] < 0.3 for x in runs)
    r = rowbag_cli("evaluate", "--track", str(LFUJI), "--utm-zone", "31N", "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "give the rows exactly once" in r.stderr


# --------------------------------------------------------------- --replay lists and refusals


def fake_replay(d: Path, bag: Path, sha: str | None = None) -> Path:
    from rowbag.identity import bag_sha256

    d.mkdir()
    (d / "summary.json").write_text(json.dumps({"bag": {"sha256": sha or bag_sha256(bag)}}))
    t = np.arange(0.0, 40.0, 0.1)
    with (d / "frames.csv").open("w") as fh:
        fh.write("t,v_cmd,w_cmd,v_odom,w_odom,v_rec_cmd,w_rec_cmd,control_source\n")
        for ti in t:
            fh.write(f"{ti:.1f},0.4,{0.1 * math.sin(ti):.4f},0.39,{0.1 * math.sin(ti - 0.3):.4f},0.4,0.0,{'pause' if 10 < ti < 12 else 'nmpc'}\n")
    return d


@pytest.fixture(scope="module")
def two_bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("bags")
    out = []
    for seed in (5, 6):
        t, en, _ = drive(0.1, 0.02, seed=seed)
        out.append(write_gps_bag(d / f"b{seed}.mcap", t, en))
    return out


def test_replay_list_as_shown_in_help(two_bags, tmp_path):
    ra, rb = fake_replay(tmp_path / "ra", two_bags[0]), fake_replay(tmp_path / "rb", two_bags[1])
    e1, n1 = ROW.start
    e2, n2 = ROW.end
    row = f"{e1},{n1},{e2},{n2}"
    for form in (["--replay", str(ra), str(rb)], ["--replay", str(ra), "--replay", str(rb)]):
        out = tmp_path / f"eval{len(form)}"
        r = rowbag_cli("evaluate", *map(str, two_bags), "--utm-row", row, *form, "-o", str(out))
        assert r.returncode == 0, r.stderr
        rep = json.loads((out / "report.json").read_text())
        assert [x["commands"]["w"]["vs_odom"]["lag_s"] for x in rep["runs"]] == [pytest.approx(0.3, abs=0.11)] * 2
        md = (out / "report.md").read_text()
        assert "Commanded (rowbag replay) vs actual, b5.mcap" in md and "vs recorded cmd_vel" in md
        assert (out / "commands.png").is_file()
    # a replay of another bag
    r = rowbag_cli("evaluate", str(two_bags[0]), "--utm-row", row, "--replay", str(rb), "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "made from another bag" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_wrong_zone_and_far_row_are_refused(two_bags, tmp_path):
    e1, n1 = ROW.start
    e2, n2 = ROW.end
    r = rowbag_cli("evaluate", str(two_bags[0]), "--utm-row", f"{e1},{n1},{e2},{n2}", "--utm-zone", "30S", "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "does not contain the track" in r.stderr and "zone 30N" in r.stderr
    r = rowbag_cli("evaluate", str(two_bags[0]), "--utm-row", f"{e1 + 5000},{n1},{e2 + 5000},{n2}", "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "no fix comes within 20 m of the row" in r.stderr and "4" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_one_row_driven_up_and_back_is_two_passes(tmp_path):
    """Along a given row and back: two passes, the second against the reversed row (its left is
    the other side), each with its own clearance window."""
    y = np.concatenate([np.arange(-2.0, 22.0, 0.08), np.arange(22.0, -2.0, -0.08)])
    x = np.where(np.arange(y.size) < y.size // 2, 1.35, 1.15)  # 0.1 m east, then 0.1 m west of x = 1.25
    t = np.arange(y.size) / 5.0
    bag = write_gps_bag(tmp_path / "back.mcap", t, ORIGIN + np.column_stack([x, y]), odom=False)
    e, n = ORIGIN + [1.25, 0.0]
    out = tmp_path / "eval"
    r = rowbag_cli("evaluate", str(bag), "--utm-row", f"{e},{n},{e},{n + 20.0}", "-o", str(out), "--no-plots")
    assert r.returncode == 0, r.stderr
    runs = json.loads((out / "report.json").read_text())["runs"]
    assert [x["pass"]["direction"] for x in runs] == ["forward", "reverse"]
    for run in runs:  # east of a northward drive is right; west of a southward drive is right too
        assert run["metrics"]["mae"] == pytest.approx(0.1, abs=0.01)
        assert run["metrics"]["clearance_time_s"] == pytest.approx(20.0 / 0.4, abs=1.0)

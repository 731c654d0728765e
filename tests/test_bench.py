"""rowbag bench: scoring of true trajectories, target counting, the table, and the reduced matrix."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from rowbag import bench
from rowbag.config import Config
from rowbag.types import Line

from tests.conftest import SHARED

STRAIGHT = np.array([[0.0, 0.0], [20.0, 0.0]])


def test_projection_straight_and_arc() -> None:
    along, lat, head = bench.project_onto_polyline(np.array([[-1, 0.5], [5, -0.2], [22, 1.0]]), STRAIGHT)
    assert np.allclose(along, [-1, 5, 22]) and np.allclose(lat, [0.5, -0.2, 1.0]) and np.allclose(head, 0)
    r = 10.0
    th = np.linspace(0, math.pi / 2, 400)
    arc = np.column_stack([r * np.sin(th), r - r * np.cos(th)])  # turning left
    p = np.array([[(r - 0.3) * math.sin(0.5), r - (r - 0.3) * math.cos(0.5)]])  # 0.3 m inside = left
    a, l, h = bench.project_onto_polyline(p, arc)
    assert a[0] == pytest.approx(5.0, abs=0.01) and l[0] == pytest.approx(0.3, abs=0.005)
    assert h[0] == pytest.approx(0.5, abs=0.01)


def test_track_metrics_of_a_known_weave() -> None:
    t = np.arange(0.0, 60.0, 0.05)
    x = 0.4 * t - 1.0
    y = 0.05 * np.sin(0.5 * t) - 0.1
    yaw = np.arctan2(np.gradient(y, t), np.gradient(x, t))
    m = bench.track_metrics(t, np.column_stack([x, y]), yaw, STRAIGHT, desired_offset=-0.1, row_length=20.0)
    assert m.completed and m.progress > 20
    assert m.clearance_time == pytest.approx(50.0, abs=0.1)
    assert m.v_avg == pytest.approx(0.4, abs=0.005)
    assert m.mae == pytest.approx(0.05 * 2 / math.pi, abs=0.003)
    assert m.mse == pytest.approx(0.05**2 / 2, rel=0.05)
    assert m.bias == pytest.approx(0.0, abs=0.01)
    assert m.w_std is not None and 0 < m.w_std < 0.05
    stuck = bench.track_metrics(t, np.column_stack([np.minimum(x, 5.0), y]), yaw, STRAIGHT, 0.0, 20.0)
    assert not stuck.completed


def _stop_and_go(stops_at: list[float], t_end: float = 80.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, t_end, 0.1)
    v = np.full(t.size, 0.4)
    x, pos, hold = np.zeros(t.size), -1.0, 0.0
    pending = sorted(stops_at)
    for i in range(t.size):
        if hold > 0:
            hold -= 0.1
        elif pending and pos >= pending[0]:
            pending.pop(0)
            hold = 3.0
        else:
            pos += v[i] * 0.1
        x[i] = pos
    return t, np.column_stack([x, np.zeros_like(x)])


def test_score_targets_counts_approached_missed_double_spurious() -> None:
    boxes = np.array([[4.0, 0.8], [9.0, -0.8], [14.0, 0.8], [17.0, -0.8]])
    t, xy = _stop_and_go([4.05, 9.1, 9.6, 5.7 + 6.0])  # box 2 twice, box 3/4 never, 11.7 spurious
    s = bench.score_targets(t, xy, STRAIGHT, boxes, match_distance=1.0)
    assert (s.boxes, s.approached, s.missed, s.double_stops, s.spurious_stops) == (4, 2, 2, 1, 1)
    assert s.stop_errors[0] == pytest.approx(0.05, abs=0.05)


def test_matrix_shape() -> None:
    full = bench.build_matrix(seeds=5)
    nav = [c for c in full if not c.n_boxes and not c.variant]
    variants = [c for c in full if c.variant]
    assert {(c.variant, c.world) for c in variants if c.variant == "input_seg"} == {("input_seg", "straight"), ("input_seg", "curved")}
    assert all(c.sensor in bench.CAMERAS for c in variants if c.variant == "input_seg")
    assert {c.sensor for c in variants if c.variant == "low_box"} == set(bench.SENSORS)
    assert all(c.controller == "nmpc" and c.lane == "center" for c in variants)
    assert len({c.group for c in nav}) == 6 * (4 * 2 + 2)  # nmpc everywhere, segmin camera+centre
    assert {c.sensor for c in nav} == {"vlp16", "os1", "d435", "d455"}
    tilted = [c for c in variants if c.variant == "tilted"]
    assert {(c.world, c.sensor) for c in tilted} == {(w, s) for w in ("straight", "curved") for s in bench.LIDARS}
    assert len(tilted) == 4 * 5 and {c.start for c in tilted} == {"centred", "off_centre"}
    cfg = bench.scenario_config(tilted[0], Config())
    assert cfg.sim.lidar_rpy_deg == list(bench.TILTED_RPY_DEG)
    assert bench.scenario_config(nav[0], Config()).sim.lidar_rpy_deg == [0.0, 0.0, 0.0]
    assert "os1" not in {c.sensor for c in bench.build_matrix(reduced=True)}
    only = bench.build_matrix(seeds=1, sensors=["os1"], target_runs=False)
    assert only and {c.sensor for c in only} == {"os1"}
    assert {c.world for c in nav} == set(bench.WORLDS) | {"orchard", "real_like"}
    starts = {c.seed: c.start for c in nav}  # seeds 3 and 4 start off the lane centre, turned
    assert starts == {0: "centred", 1: "centred", 2: "centred", 3: "off_centre", 4: "off_centre"}
    assert all(c.sensor in bench.CAMERAS and c.lane == "center" for c in nav if c.controller == "segmin")
    assert all(len([c for c in nav if c.group == g]) == 5 for g in {c.group for c in nav})
    boxes = [c for c in full if c.n_boxes]
    assert sum(c.n_boxes for c in boxes) >= 14 and all(3 <= c.n_boxes <= 5 and c.odom_drift for c in boxes)
    reduced = bench.build_matrix(reduced=True)
    assert len({c.group for c in reduced if not c.n_boxes}) == len([c for c in reduced if not c.n_boxes])
    assert len({c.name for c in full}) == len(full)
    right = bench.build_matrix(seeds=5, lanes=["right"], controllers=["nmpc"], target_runs=False)
    assert right == [c for c in full if c.lane == "right" and c.controller == "nmpc" and not c.n_boxes]
    assert not bench.build_matrix(reduced=True, variant_runs=False, worlds=["straight"], target_runs=False)[-1].variant


def test_variant_rows_checks_and_input_seg_thesis_column() -> None:
    seg = bench.Case("nmpc", "straight", "d435", "center", 0, 6.0, variant="input_seg")
    plain = bench.Case("nmpc", "straight", "vlp16", "center", 0, 6.0)
    grass = bench.Case("nmpc", "straight", "vlp16", "center", 0, 12.0, variant="tall_grass")
    box = bench.Case("nmpc", "straight", "vlp16", "center", 0, 12.0, variant="low_box")
    bare = bench.Case("nmpc", "straight", "vlp16", "center", 0, 12.0, variant="bare_lane")
    recs = [_fake_record(c, 0.03, 0.02) for c in (seg, plain, grass, box, bare)]
    recs[3]["metrics"]["completed"] = False  # it stops in front of the box
    recs[3]["lane_obstacle"] = {"min_body_clearance": 0.09, "min_base_clearance": 0.4, "passed": False}
    rows = bench.aggregate(recs)
    assert [r["variant"] for r in rows] == ["", "input_seg", "low_box", "tall_grass", "bare_lane"]
    by = {(r["sensor"], r["variant"]): r for r in rows}
    assert by[("d435", "input_seg")]["thesis"]["label"] == "PCD cam, input seg"
    assert by[("vlp16", "low_box")]["thesis"] is None
    checks = bench.checks(rows, bench.aggregate_targets(recs))
    assert all(c["pass"] for c in checks), [c for c in checks if not c["pass"]]
    names = [c["check"] for c in checks]
    assert any("low_box 0 collisions" in n for n in names) and any("tall_grass w_std" in n for n in names)
    assert "T6.5 PCD cam, input seg" in bench.markdown(rows, bench.aggregate_targets(recs), checks)
    recs[3]["lane_obstacle"]["min_body_clearance"] = 0.0  # touched it
    recs[2]["w_std"] = None
    recs[2]["metrics"]["w_std"] = 0.05  # tall grass made it weave
    failed = [c["check"] for c in bench.checks(bench.aggregate(recs), bench.aggregate_targets(recs)) if not c["pass"]]
    assert any("low_box" in n for n in failed) and any("tall_grass w_std" in n for n in failed)


def _fake_record(case: bench.Case, mae: float, w_std: float, collisions: int = 0) -> dict:
    m = {"clearance_time": 50.0, "cum_gamma_avg": 0.01, "gamma_std": 0.02, "v_avg": 0.395, "w_std": w_std,
         "mae": mae, "mse": mae * mae, "bias": 0.0, "completed": True, "progress": 20.5}
    return {"case": bench.case_dict(case), "metrics": m, "collisions": collisions, "min_clearance": 0.3,
            "targets": None, "error": None}


def test_table_checks_and_thesis_column() -> None:
    cases = [bench.Case("nmpc", "straight", "d435", "center", s, 20.0) for s in range(2)]
    cases += [bench.Case("segmin", "straight", "d435", "center", s, 20.0) for s in range(2)]
    recs = [_fake_record(c, 0.03 if c.controller == "nmpc" else 0.09, 0.02 if c.controller == "nmpc" else 0.08)
            for c in cases]
    box = bench.Case("nmpc", "straight", "d435", "center", 100, 16.0, n_boxes=3, odom_drift=True)
    recs.append({**_fake_record(box, 0.03, 0.02), "targets": {"boxes": 3, "approached": 3, "missed": 0,
                 "double_stops": 0, "spurious_stops": 0, "stop_errors": [0.1, 0.0, 0.05]}})
    rows = bench.aggregate(recs)
    assert [r["controller"] for r in rows] == ["nmpc", "segmin"]
    assert rows[0]["mae"]["mean"] == pytest.approx(0.03) and rows[0]["mae"]["n"] == 2
    assert rows[0]["thesis"]["table"] == "6.5" and rows[1]["thesis"] is None
    targets = bench.aggregate_targets(recs)
    assert targets["boxes"] == 3 and targets["approached"] == 3
    checks = bench.checks(rows, targets)
    assert all(c["pass"] for c in checks), checks
    md = bench.markdown(rows, targets, checks)
    assert "T6.5 PCD cam, no seg" in md and "0.030 ± 0.000" in md and "[x] every box approached" in md
    recs[0]["collisions"] = 1
    assert not all(c["pass"] for c in bench.checks(bench.aggregate(recs), targets))


def test_path_obstacle_is_a_point_near_the_lane_mid_line_ahead() -> None:
    left, right = Line(0.1, 1.0), Line(0.1, -0.6)  # mid line y = 0.1 x + 0.2
    on_path = np.array([[1.5, 0.1 * 1.5 + 0.2 + 0.3]])
    assert bench.path_obstacle(left, right, on_path, 0.35, 2.0)
    assert not bench.path_obstacle(left, right, on_path + [0.0, 0.1], 0.35, 2.0)  # beside the path
    assert not bench.path_obstacle(left, right, on_path + [1.0, 0.1], 0.35, 2.0)  # beyond reach
    assert not bench.path_obstacle(left, right, -on_path, 0.35, 2.0)  # behind
    assert not bench.path_obstacle(None, right, on_path, 0.35, 2.0)
    assert not bench.path_obstacle(left, right, np.zeros((0, 2)), 0.35, 2.0)


def test_lane_perception_error_is_zero_for_the_true_lane_and_sees_a_bias() -> None:
    t = np.arange(0.0, 5.0, 0.1)
    truth = {"poses": {"t": list(t), "x": list(0.4 * t), "y": [0.1] * t.size, "yaw": [0.05] * t.size}}
    # desired path 0.2 m right of the centre line; rover 0.3 m left of it, heading 0.05 rad left
    d, g = 0.3, -0.05  # the path in the rover frame: 0.3 m to the right, pointing 0.05 rad right
    exact = [(s, -d * math.cos(g), g) for s in t[::5]]
    e, h = bench.lane_perception_error(exact, truth, STRAIGHT, -0.2)
    assert e == pytest.approx(0.0, abs=2e-3) and h == pytest.approx(0.0, abs=1e-9)
    e, h = bench.lane_perception_error([(s, b + 0.02, a + 0.01) for s, b, a in exact], truth, STRAIGHT, -0.2)
    assert e == pytest.approx(0.02, abs=2e-3) and h == pytest.approx(0.01, abs=1e-9)
    assert bench.lane_perception_error([], truth, STRAIGHT, 0.0) == (None, None)
    # a 0.5 m lane error in the frames before x = 1 m (a start before the row): only ``along`` leaves it out
    start_bias = [(s, b + (0.5 if 0.4 * s < 1.0 else 0.0), a) for s, b, a in exact]
    e, _ = bench.lane_perception_error(start_bias, truth, STRAIGHT, -0.2)
    assert e > 0.3
    e, _ = bench.lane_perception_error(start_bias, truth, STRAIGHT, -0.2, along=(1.0, 10.0))
    assert e == pytest.approx(0.0, abs=2e-3)
    assert bench.lane_perception_error(start_bias, truth, STRAIGHT, -0.2, along=(5.0, 10.0)) == (None, None)


def test_failing_checks_say_why() -> None:
    cases = [bench.Case("nmpc", "curved", "d435", "center", 0, 20.0)]
    rec = _fake_record(cases[0], 0.12, 0.09)
    rec["metrics"].update(bias=-0.11, path_obstacle_fraction=0.3, completed=False, progress=12.0)
    rows = bench.aggregate([rec])
    checks = bench.checks(rows, bench.aggregate_targets([rec]))
    failed = [c for c in checks if not c["pass"]]
    assert failed and all("30% of NMPC frames" in c["why"] and "bias -0.110" in c["why"] for c in failed)
    assert "1 of 1 runs unfinished (mean progress 12.0 m)" in failed[-1]["why"]
    assert "— why: obstacle points" in bench.markdown(rows, bench.aggregate_targets([rec]), checks)
    fine = bench.aggregate([_fake_record(cases[0], 0.05, 0.03)])
    assert all(c["pass"] and "why" not in c for c in bench.checks(fine, bench.aggregate_targets([])))


def test_nmpc_trailing_segmin_says_why() -> None:
    recs = [_fake_record(bench.Case(c, "straight", "d455", "center", 0, 20.0), 0.04 if c == "nmpc" else 0.01,
                         0.03 if c == "nmpc" else 0.02) for c in ("nmpc", "segmin")]
    recs[0]["metrics"]["path_obstacle_fraction"] = 0.2
    checks = {c["check"]: c for c in bench.checks(bench.aggregate(recs), bench.aggregate_targets(recs))}
    mae, w = checks["straight/d455/center NMPC mae < SegMin mae"], checks["straight/d455/center NMPC w_std < SegMin w_std"]
    assert not mae["pass"] and "20% of its frames" in mae["why"] and "thesis' best" not in mae["why"]
    assert not w["pass"] and "within the thesis' best (0.034)" in w["why"]
    recs[0]["metrics"].update(lane_offset_rmse=0.06, lane_heading_rmse=0.03, path_obstacle_fraction=0.0)
    checks = {c["check"]: c for c in bench.checks(bench.aggregate(recs), bench.aggregate_targets(recs))}
    assert "off the true lane by 0.060 m / 0.030 rad RMS" in checks["straight/d455/center NMPC mae < SegMin mae"]["why"]


def test_one_segmin_run_in_closed_loop(tmp_path) -> None:
    """The SegMin driver really drives the simulator (the scripted driver would weave ±0.15 m)."""
    case = bench.Case("segmin", "straight", "d455", "center", 0, 3.0)
    rec = bench.run_case(case, tmp_path, Config(), None, keep_logs=False)
    assert rec["error"] is None and rec["collisions"] == 0 and rec["min_clearance"] > 0.2
    assert rec["metrics"]["completed"] and rec["metrics"]["mae"] < 0.05
    assert rec["metrics"]["v_avg"] > 0.3 and rec["gps_evaluate"]["mae"] is not None
    assert not list(tmp_path.iterdir())  # logs removed unless keep_logs


@pytest.fixture(scope="module")
def reduced(tmp_path_factory) -> dict:
    """The whole reduced matrix in closed loop, once (one seed per cell, short rows); the
    riseholme world only where the surveyed vineyard is available."""
    out = tmp_path_factory.mktemp("bench")
    vines = SHARED / "field" / "riseholme" / "vines_latlon.csv"
    worlds = [w for w in bench.WORLDS if w != "riseholme" or vines.is_file()]
    # the variant lanes (input seg, low box, tall grass) stay out of the suite (time); their checks
    # are unit-tested above, their closed loop is benchmarks/obstacles.py --closed-loop
    cases = bench.build_matrix(reduced=True, worlds=worlds, variant_runs=False)
    t0 = time.perf_counter()
    report = bench.run_bench(cases, out, Config(), jobs=2, vines_csv=vines if vines.is_file() else None)
    print(f"reduced matrix: {len(cases)} runs in {time.perf_counter() - t0:.0f} s")
    doc = json.loads((out / "bench.json").read_text())
    assert (out / "bench.md").read_text() == report["markdown"]
    return doc


def _rows(doc: dict, controller: str) -> list[dict]:
    return [r for r in doc["table"] if r["controller"] == controller]


@pytest.mark.slow
def test_reduced_matrix_every_run_scored(reduced: dict) -> None:
    assert not [r["error"] for r in reduced["records"] if r["error"]]
    assert reduced["runs"] == len(reduced["records"]) and len(_rows(reduced, "segmin")) >= 6
    for r in reduced["records"]:
        assert r["min_clearance"] is not None and r["sim"]["messages"] > 0 and r["metrics"]["progress"] is not None


@pytest.mark.slow
def test_reduced_matrix_segmin_completes_without_collision(reduced: dict) -> None:
    for row in _rows(reduced, "segmin"):
        cell = f"{row['world']}/{row['sensor']}"
        assert row["collisions"] == 0 and row["completed"] == row["runs"], cell
        assert row["mae"]["mean"] < 0.25, cell


# Cells the NMPC does not complete yet (measured): none. The last one, the D435 cloud in the
# centre lane of the 6 m curved row (seed 0: the camera's row-width estimate collapsed at the
# curve start and the standstill guard failed the mission), completes since the changes of
# issue 8, session 4 (the row detector's short-border refit and two-zone side memory,
# nmpc.guard_radius); which one did it was not isolated.
KNOWN_INCOMPLETE: set[tuple[str, str, str]] = set()


@pytest.mark.slow
def test_reduced_matrix_nmpc_completes_without_collision(reduced: dict) -> None:
    rows = _rows(reduced, "nmpc")
    hits = [f"{r['world']}/{r['sensor']}/{r['lane']}: {r['collisions']} collisions" for r in rows if r["collisions"]]
    assert not hits, hits
    bad = [f"{r['world']}/{r['sensor']}/{r['lane']}: {r['completed']}/{r['runs']} done" for r in rows
           if r["completed"] != r["runs"] and (r["world"], r["sensor"], r["lane"]) not in KNOWN_INCOMPLETE
           and r["variant"] != "low_box"]  # it stops in front of the box (its own check)
    assert not bad, bad


@pytest.mark.slow
def test_reduced_matrix_nmpc_straight_rows_loose_bounds(reduced: dict) -> None:
    for row in _rows(reduced, "nmpc"):
        if row["world"] == "straight" and row["lane"] == "center" and row["variant"] in ("", "tall_grass"):
            assert row["mae"]["mean"] < 0.10 and row["v_avg"]["mean"] > 0.35, row["sensor"]


@pytest.mark.slow
def test_reduced_matrix_target_row_every_box_once(reduced: dict) -> None:
    t = reduced["targets"]
    assert t["boxes"] == 3 and t["collisions"] == 0
    assert t["approached"] == 3 and t["missed"] == 0 and t["spurious_stops"] == 0, t
    # The mission approaches every box exactly once: one label, one target_reached per box (the
    # far, partial views of a box are marked truncated and no longer get a label of their own).
    (run,) = [r for r in reduced["records"] if r["case"]["n_boxes"]]
    assert run["targets"]["reached_events"] == 3, run["targets"]
    # 0.3 m before box 3 a gap in the right vine row bends the right lane line by ~40° (status
    # ok): the NMPC rejects the lines for a frame or two and keeps its decayed command; a longer run
    # of rejections goes to the fallback (never a standstill counted as a second stop).
    assert t["double_stops"] == 0, t


@pytest.mark.parametrize("passed, code", [(True, 0), (False, 1)])
def test_bench_command_exits_1_when_a_check_fails(tmp_path, monkeypatch, passed: bool, code: int) -> None:
    """The command's exit code follows the checks of the report run_bench returns."""
    from typer.testing import CliRunner

    from rowbag.cli import app

    check = {"check": "straight/vlp16/center MAE <= 0.05", "value": 0.2, "pass": passed}
    monkeypatch.setattr(bench, "run_bench", lambda *a, **k: {"checks": [check], "markdown": "table\n"})
    result = CliRunner().invoke(app, ["bench", "-o", str(tmp_path), "--worlds", "straight", "--no-targets"])
    assert result.exit_code == code, result.output
    assert ("1 of 1 checks failed" in result.output) == (not passed)

"""Running the bench: every case simulated in closed loop (in parallel processes), scored, and
bench.json / bench.md written."""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from rowbag import __version__
from rowbag.bench.matrix import INPUT_SEG, SCENE_VARIANTS, TILTED, TILTED_RPY_DEG, Case, case_dict
from rowbag.bench.report import aggregate, aggregate_targets, checks, markdown
from rowbag.bench.scoring import (
    NmpcFrameProbe,
    drive_lane,
    gps_evaluate,
    lane_obstacle_clearance,
    lane_perception_error,
    min_clearance,
    scene_of,
    score_run,
)
from rowbag.config import Config
from rowbag.outputs.summary import json_safe


def run_bench(cases: list[Case], outdir: Path, cfg: Config, jobs: int = 1, vines_csv: Path | None = None,
              keep_logs: bool = False, progress: bool = False) -> dict[str, Any]:
    """Run every case (``jobs`` processes), score, write ``bench.json`` + ``bench.md``.

    Returns the report document plus its ``markdown``. Records are in case order whatever the
    completion order; wall-clock figures are only in the fields named ``wall_s``.
    """
    outdir = Path(outdir)
    (outdir / "runs").mkdir(parents=True, exist_ok=True)
    cfg_dict = cfg.to_dict()
    args = [(c, str(outdir / "runs"), cfg_dict, None if vines_csv is None else str(vines_csv), keep_logs) for c in cases]
    t0 = time.perf_counter()
    records: list[dict[str, Any]] = [{} for _ in cases]
    if jobs <= 1:
        for i, a in enumerate(_progress(args, progress, len(args))):
            records[i] = _run_case_safe(*a)
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(_run_case_safe, *a): i for i, a in enumerate(args)}
            for fut in _progress(as_completed(futures), progress, len(args)):
                records[futures[fut]] = fut.result()
    rows = aggregate(records)
    targets = aggregate_targets(records)
    check_list = checks(rows, targets)
    doc = {
        "rowbag_version": __version__,
        "config_hash": cfg.hash(),
        "runs": len(records),
        "table": rows,
        "targets": targets,
        "checks": check_list,
        "records": records,
        "wall_s": round(time.perf_counter() - t0, 3),
    }
    md = markdown(rows, targets, check_list)
    (outdir / "bench.json").write_text(json.dumps(json_safe(doc), indent=1, sort_keys=False) + "\n")
    (outdir / "bench.md").write_text(md)
    return {**doc, "markdown": md}


def _progress(items: Iterable, enabled: bool, total: int) -> Iterable:
    """A progress bar over the runs on a terminal (runs done, elapsed, ETA), a plain line per
    finished run otherwise; nothing with --quiet."""
    import sys

    from rowbag import verbosity

    if not enabled or verbosity.level() <= verbosity.QUIET:
        yield from items
        return
    if not sys.stderr.isatty():
        t0 = time.perf_counter()
        for k, item in enumerate(items, 1):
            yield item
            print(f"rowbag bench: {k}/{total} runs done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn("ETA"), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("closed-loop runs", total=total)
        for item in items:
            yield item
            bar.advance(task)


def _run_case_safe(case: Case, runs_dir: str, cfg_dict: dict, vines_csv: str | None, keep_logs: bool) -> dict[str, Any]:
    """``run_case`` that turns a failure into a record with ``error`` (one line) instead of raising."""
    t0 = time.perf_counter()
    try:
        rec = run_case(case, Path(runs_dir), Config.from_dict(cfg_dict), None if vines_csv is None else Path(vines_csv), keep_logs)
    except Exception as exc:  # noqa: BLE001 - one failed run must not abort the matrix
        rec = {"case": case_dict(case), "metrics": {}, "collisions": 0, "min_clearance": None, "targets": None,
               "error": f"{type(exc).__name__}: {exc}".splitlines()[0]}
    rec["wall_s"] = round(time.perf_counter() - t0, 3)
    return rec


def scenario_config(case: Case, cfg: Config) -> Config:
    """The configuration of one case: lane choice for the NMPC and the evaluation, row length,
    stronger odometry drift for target runs (gyro bias and wheel-scale error x2.5), the LIDAR's
    mount of the tilted variant."""
    from rowbag.bench.matrix import OFF_CENTRE
    from rowbag.sim.world import REAL_LIKE

    sim: dict[str, Any] = {"row_length": case.row_length}
    if case.world == "real_like":
        sim.update(REAL_LIKE)
    if case.start == "off_centre":
        sign = 1.0 if case.seed % 2 == 0 else -1.0
        sim.update(start_lateral=sign * OFF_CENTRE[0], start_yaw_deg=-sign * OFF_CENTRE[1])
    if case.variant == TILTED:
        sim["lidar_rpy_deg"] = list(TILTED_RPY_DEG)
    if case.odom_drift:
        sim.update(odom_gyro_bias=2.5 * cfg.sim.odom_gyro_bias, odom_scale_error=2.5 * cfg.sim.odom_scale_error)
    rows: dict[str, Any] = {"lane": "middle" if case.lane == "center" else case.lane}
    if case.variant == INPUT_SEG:
        rows["input_seg"] = "exg"
    return cfg.replace(rows=rows, evaluate={"lane": case.lane}, sim=sim)


def lane_length(case: Case, cfg: Config, vines_csv: Path | None) -> float:
    """Length (m) of lane the run drives and is scored on: the simulator builds synthetic rows of
    ``case.row_length``; a surveyed lane has its own length, of which the first
    ``case.row_length`` metres are used when it is longer (short rows of the reduced matrix)."""
    if case.world != "riseholme":
        return case.row_length
    from rowbag.sim.world import arc_lengths, build_world

    world = build_world("riseholme", cfg.sim, case.seed, vines_csv=vines_csv, targets=0)
    return min(float(arc_lengths(world.lane.polyline)[-1]), case.row_length)


def run_duration(length: float, case: Case, cfg: Config) -> float:
    """Simulated seconds: from the start pose to 0.5 m past the row's end at 90 % of v_max (a run
    counts as completed from 1 m before the end), plus each box's pause and 3 s to stop and go;
    NMPC runs also get the longest standstill recovery of the mission (mission.blocked_after_s
    of standing still, then a fallback of at most fallback.timeout): a run that needed one is
    slower (clearance time, v_avg), not cut off."""
    v = 0.9 * min(cfg.nmpc.v_max, cfg.baseline.v_max)
    recovery = cfg.mission.blocked_after_s + cfg.fallback.timeout if case.controller == "nmpc" and cfg.mission.blocked_after_s > 0 else 0.0
    return round((cfg.sim.start_backoff + length + 0.5) / v + case.n_boxes * (cfg.mission.pause_s + 3.0) + recovery, 1)


def run_case(case: Case, runs_dir: Path, cfg: Config, vines_csv: Path | None, keep_logs: bool) -> dict[str, Any]:
    """Simulate one case in closed loop and score it (see module doc)."""
    from rowbag.sim import simulate as sim_mod

    cfg = scenario_config(case, cfg)
    if case.world == "riseholme" and vines_csv is None:
        raise ValueError("the riseholme world needs a vines CSV")
    length = lane_length(case, cfg, vines_csv)
    needs_images = case.controller == "segmin" or case.n_boxes > 0
    opts = sim_mod.SimOptions(
        world=case.sim_world, vines=vines_csv if case.world == "riseholme" else None, sensor=case.sensor,
        driver="rowbag" if case.controller == "nmpc" else "scripted", duration=run_duration(length, case, cfg),
        seed=case.seed, targets=case.n_boxes, image_mode="both" if needs_images else "cloud",
    )
    out = runs_dir / f"{case.name}.mcap"
    probe = NmpcFrameProbe(cfg)
    factory = _segmin_factory(cfg) if case.controller == "segmin" else _nmpc_factory(cfg, probe)
    scene = scene_of(case) if case.variant in SCENE_VARIANTS else None
    result = sim_mod.simulate(opts, cfg, out, driver_factory=factory, world=None if scene is None else scene.world)
    truth = json.loads(result.truth.read_text())
    record = score_run(case, truth, cfg)
    if scene is not None and scene.body is not None:
        b = scene.body
        record["lane_obstacle"] = lane_obstacle_clearance(truth, {"centre": b.centre, "size": b.size, "yaw": b.yaw})
    if case.controller == "nmpc":
        record["metrics"]["path_obstacle_fraction"] = probe.fraction
        centre = np.asarray(drive_lane(truth)["world"], float)
        e, g = lane_perception_error(probe.lanes, truth, centre, record["desired_offset"])
        record["metrics"]["lane_offset_rmse"], record["metrics"]["lane_heading_rmse"] = e, g
        # the same inside the row only (the thesis metrics' window): without the headland frames of a start
        e, g = lane_perception_error(probe.lanes, truth, centre, record["desired_offset"], (0.0, record["row_length"]))
        record["metrics"]["lane_offset_rmse_in_row"], record["metrics"]["lane_heading_rmse_in_row"] = e, g
    record["sim"] = {"duration_s": result.sim_seconds, "messages": sum(result.messages.values()),
                     "gps_degraded_fraction": result.gps_degraded_fraction}
    record["gps_evaluate"] = gps_evaluate(out, truth, cfg) if case.world != "curved" else None
    if record["gps_evaluate"]:
        record["metrics"]["mae_gps"] = record["gps_evaluate"].get("mae")
    record["min_clearance"] = min_clearance(case, truth, cfg, vines_csv)
    if not keep_logs:
        out.unlink(missing_ok=True)
        result.truth.unlink(missing_ok=True)
    return record



def _nmpc_factory(cfg: Config, probe: NmpcFrameProbe) -> Callable[..., Any]:
    """``rowbag simulate --driver rowbag``'s driver, with ``probe`` fed every cloud frame."""
    from rowbag.sim.drivers import RowbagDriver
    from rowbag.sim.sensors import CloudFrame

    class ProbedRowbagDriver(RowbagDriver):
        def on_frame(self, frame: Any) -> Any:
            command = super().on_frame(frame)
            if isinstance(frame, CloudFrame):
                probe.add(self.navigator.last_frame)
            return command

    return lambda opts, cfg_, *args, **kwargs: ProbedRowbagDriver(cfg_)


def _segmin_factory(cfg: Config) -> Callable[..., Any]:
    from rowbag.baselines.segmin import SegMinDriver

    return lambda *args, **kwargs: SegMinDriver(cfg.baseline)

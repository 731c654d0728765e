"""Low obstacles versus vegetation (issue 15): per sensor and case, recall and false-obstacle rate.

    PYTHONPATH=. python benchmarks/obstacles.py [--sensors vlp16,os1,d435,d455] [--seeds 1] [--step 0.1] [--lidar-rpy R,P,Y]
    PYTHONPATH=. python benchmarks/obstacles.py --closed-loop [--sensors vlp16,d435]

Open loop: each case (``rowbag.sim.obstacle_scenes``: a body on the lane centre, or vegetation
alone) is rendered from poses driving towards it, every ``--step`` m, and row detection runs on
every frame with the default configuration. Per case:

- ``recall``: of the frames in which the body is within 4 m of base_link *and* the cloud holds at
  least 3 points on it 3 cm or more above the ground (``visible_frames``), the fraction whose
  obstacle points include one on the body (its footprint + 0.1 m). ``recall_within_4m`` counts
  every frame within 4 m, visible or not (a VLP-16 on a 0.75 m mast cannot see a 0.15 m box
  nearer than ~2.2 m: its lowest beam is at -15 deg).
- ``false_rate``: frames with an obstacle point on the rover's path (the lane's middle 1 m, up to
  4 m ahead) that is not on the body.
- ``false_rate_memory``, ``recall_memory``: the same for what the NMPC is handed: the frames'
  points and views fed through the obstacle memory (``rowbag.control.obstacle_memory``, default
  ``nmpc`` keys) with the true poses; recall over every frame with the body within the memory's
  range (``nmpc.obstacle_memory_range``, 3 m; the NMPC reaches 2.1 m), visible or not (the
  memory keeps a body the sensor no longer sees close in).
- ``low_ms``: median wall time of the low-band step per frame (``low_band`` + the share of
  ``obstacles``), and ``detect_ms`` of the whole detector.

Closed loop (``--closed-loop``): rowbag's pipeline drives the rover (``rowbag.sim.simulate`` with
the rowbag driver) down a 12 m lane holding a low body (alone, or in grass patches), and down
the simulator's straight world with its default tall-grass patches; per run: collisions,
the closest approach of the rover's body to the obstacle, whether it stopped or passed, v_avg.
Prints JSON.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rowbag.config import Config, NmpcConfig, RowsConfig  # noqa: E402
from rowbag.control.nmpc import reach_radius  # noqa: E402
from rowbag.control.obstacle_memory import ObstacleMemory  # noqa: E402
from rowbag.types import Pose2D  # noqa: E402
from rowbag.perceive import RowDetector  # noqa: E402
from rowbag.sim.obstacle_scenes import BODIES, SENSORS, approach_frames, build_scene, score  # noqa: E402

VEG_ONLY = ("short_grass", "tall_grass", "grass_patches", "sim_patches", "weeds")
MIXED = (("box_0.20", "tall_grass"), ("box_0.15", "grass_patches"))


def run_case(sensor: str, body: str | None, vegetation: str, seeds: int, step: float, cfg: RowsConfig,
             lidar_rpy: tuple[float, float, float] | None = None) -> dict:
    visible = hits = within = hits_within = false = frames = 0
    m_hits = m_within = m_false = 0
    detect_ms, low_ms = [], []
    ncfg = NmpcConfig()
    for seed in range(seeds):
        scene = build_scene(body, vegetation, seed)
        det = RowDetector(cfg)
        memory = ObstacleMemory(ncfg.obstacle_memory_cell, max(reach_radius(ncfg), ncfg.obstacle_memory_range),
                                ncfg.obstacle_radius, ncfg.obstacle_memory_min_views, ncfg.obstacle_memory_forget_after)
        for f in approach_frames(scene, sensor, step=step, seed=seed, lidar_rpy_deg=lidar_rpy):
            t0 = time.perf_counter()
            res = det.detect(f.xyz, f.sensor_to_base, f.stamp)
            detect_ms.append((time.perf_counter() - t0) * 1e3)
            low_ms.append(det.last_step_ms.get("low_band", 0.0) + det.last_step_ms.get("obstacles", 0.0))
            s = score(scene, f, res.obstacles)
            b2w = f.base_to_world
            pose = Pose2D(float(b2w[0, 3]), float(b2w[1, 3]), float(np.arctan2(b2w[1, 0], b2w[0, 0])))
            sm = score(scene, f, memory.update(res.obstacles, pose, res.view).astype(np.float32))
            frames += 1
            false += s.false_on_path
            m_false += sm.false_on_path
            if s.body_distance <= 4.0:
                within += 1
                hits_within += s.hit
                if s.body_points >= 3:
                    visible += 1
                    hits += s.hit
            if s.body_distance <= memory.reach:
                m_within += 1
                m_hits += sm.hit
    out = {"frames": frames, "false_rate": round(false / max(frames, 1), 4),
           "false_rate_memory": round(m_false / max(frames, 1), 4),
           "detect_ms": round(float(np.median(detect_ms)), 3), "obstacles_ms": round(float(np.median(low_ms)), 3)}
    if body is not None:
        out.update(visible_frames=visible, recall=round(hits / max(visible, 1), 4),
                   recall_within_4m=round(hits_within / max(within, 1), 4),
                   recall_memory=round(m_hits / max(m_within, 1), 4))
    return out


def open_loop(sensors: list[str], seeds: int, step: float, rows: dict | None = None,
              lidar_rpy: tuple[float, float, float] | None = None) -> dict:
    cfg = dataclasses.replace(RowsConfig(), **(rows or {}))
    result: dict = {}
    for sensor in sensors:
        cases: dict = {}
        for body in BODIES:
            cases[body] = run_case(sensor, body, "none", seeds, step, cfg, lidar_rpy)
        for body, veg in MIXED:
            cases[f"{body}+{veg}"] = run_case(sensor, body, veg, seeds, step, cfg, lidar_rpy)
        for veg in VEG_ONLY:
            cases[veg] = run_case(sensor, None, veg, seeds, step, cfg, lidar_rpy)
        bodies = [c for k, c in cases.items() if "recall" in c]
        cases["summary"] = {
            "min_recall": min(c["recall"] for c in bodies),
            "max_false_rate_vegetation": max(cases[v]["false_rate"] for v in VEG_ONLY),
            "min_recall_memory": min(c["recall_memory"] for c in bodies),
            "max_false_rate_memory_vegetation": max(cases[v]["false_rate_memory"] for v in VEG_ONLY),
            "targets": {"recall": 0.95, "false_rate": 0.02},
        }
        result[sensor] = cases
    return result


def closed_loop(sensors: list[str]) -> dict:
    from rowbag.sim.rover import ROVERS, footprint_points
    from rowbag.sim.simulate import SimOptions, simulate

    # low bodies on the obstacle scenes' lane; "sim_grass": the simulator's straight world with its
    # default tall-grass patches (4 rows, 12 m), no obstacle
    runs = [("box_0.20", "none"), ("box_0.30", "grass_patches"), ("none", "sim_grass")]
    out: dict = {}
    for sensor in sensors:
        for body, veg in runs:
            opts = SimOptions(world="straight", sensor=sensor, driver="rowbag", duration=45.0, image_mode="cloud",
                              targets=0, obstacles=0, seed=0, decimation=4)
            cfg = Config()
            if veg == "sim_grass":
                cfg.sim.rows, cfg.sim.row_length = 4, 12.0
                scene = None
            else:
                scene = build_scene(None if body == "none" else body, veg, 0)
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                res = simulate(opts, cfg, Path(tmp) / "run.mcap", world=None if scene is None else scene.world)
                truth = json.loads(res.truth.read_text())
                wall = time.perf_counter() - t0
            p = truth["poses"]
            x, v = np.asarray(p["x"]), np.asarray(p["v"])
            moving = v > 0.05
            entry = {"collisions": len(truth["collisions"]), "v_avg": round(float(v[moving].mean()) if moving.any() else 0.0, 3),
                     "x_end": round(float(x[-1]), 2), "wall_s": round(wall, 1),
                     "events": sorted({e["kind"] for e in truth["mission_events"]})}
            if scene is not None and scene.body is not None:
                b = scene.body
                body_pts = footprint_points(ROVERS["jackal"])[:, :2]
                gaps = []
                for px, py, yaw in zip(p["x"], p["y"], p["yaw"]):
                    c, s = np.cos(yaw), np.sin(yaw)
                    pts = body_pts @ np.array([[c, s], [-s, c]]) + [px, py] - np.asarray(b.centre[:2])
                    cb, sb = np.cos(b.yaw), np.sin(b.yaw)
                    local = np.column_stack([pts[:, 0] * cb + pts[:, 1] * sb, -pts[:, 0] * sb + pts[:, 1] * cb])
                    gaps.append(np.linalg.norm(np.maximum(np.abs(local) - np.asarray(b.size[:2]) / 2, 0.0), axis=1).min())
                entry["min_clearance_m"] = round(float(np.min(gaps)), 3)
                entry["passed"] = bool(x[-1] > b.centre[0] + b.size[0] / 2)
            out[f"{sensor}/{body}+{veg}"] = entry
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sensors", default=",".join(SENSORS))
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--step", type=float, default=0.1, help="m between frames")
    ap.add_argument("--closed-loop", action="store_true")
    ap.add_argument("--lidar-rpy", default="", help="open loop: the LIDARs' mount roll,pitch,yaw in deg (default level)")
    ap.add_argument("--rows", default="{}", help='open loop: rows keys over the defaults, JSON ({"obstacle_face_max_jumps": 0.3})')
    args = ap.parse_args()
    import cv2

    cv2.setNumThreads(1)
    sensors = [s for s in args.sensors.split(",") if s]
    load = os.getloadavg()
    rpy = tuple(float(v) for v in args.lidar_rpy.split(",")) if args.lidar_rpy else None
    body = closed_loop(sensors) if args.closed_loop else open_loop(sensors, args.seeds, args.step, json.loads(args.rows), rpy)
    print(json.dumps({"mode": "closed_loop" if args.closed_loop else "open_loop", "seeds": args.seeds,
                      **({"lidar_rpy_deg": list(rpy)} if rpy else {}), **body,
                      "load_average": {"before": [round(x, 2) for x in load],
                                       "after": [round(x, 2) for x in os.getloadavg()]}}, indent=2))


if __name__ == "__main__":
    main()

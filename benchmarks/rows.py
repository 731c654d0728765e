"""Row detection speed (issue 4): median / p95 ms per frame and per step, one core.

    /work/venv/bin/python benchmarks/rows.py [--frames 60]

Clouds: a 640x480 D435-like depth frame under a pergola canopy (every pixel returns, 307k points)
and a VLP-16 scan (16 x 1800 rays, ~27k returns) of the same synthetic vineyard. Prints JSON.

For the same clouds it also times the open3d route the guide suggests (``open3d_ms``: transform,
``voxel_down_sample``, crop, ``remove_statistical_outlier``), the detector with
``outlier_method: open3d``, and the ratio to rowbag's lattice route, all medians of one run.

``low_obstacles``: the same clouds with ``rows.obstacle_low`` off (the thesis' single height
threshold) and on, interleaved frame by frame in one run: median ms per frame of each and the
difference (issue 15's budget: at most 1 ms). ``vegetation_mask_ms``: the excess-green mask
(``rows.input_seg: exg``) on a 640x480 colour image, median.

``border_bias_mm``: mean signed error of the detected borders at x = 2.5 m (positive: into the
lane) on rows of known wall position, without and with 1 cm range noise (three poses each).

``library_vs_ours_ms``: the evidence for the hand-written paths row detection takes instead of a
library call (issue 19), median ms of each on the D435 frame's data, same results: row selection
of (N, 2) arrays (boolean / fancy index vs ``np.compress`` / ``np.take``), ``np.median`` vs
``lines.median``, ``connectedComponentsWithStats`` vs ``solid_bodies``, a sort vs the bitmap for
the distinct outside voxels, and the x, y column gathers vs 12-byte items.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: open3d / OpenBLAS

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rowbag.config import RowsConfig  # noqa: E402
from rowbag.perceive import RowDetector  # noqa: E402
from rowbag.types import Line  # noqa: E402
from tests.synthetic_rows import Box, d435_cloud, vineyard, vlp16_cloud  # noqa: E402

BIAS_POSES = ((0.0, 0.0), (0.2, 4.0), (-0.15, -6.0))  # (offset m, yaw deg)


def run(xyz: np.ndarray, t: np.ndarray, frames: int, cfg: RowsConfig) -> dict:
    return run_side_by_side(xyz, t, frames, {"main": cfg})["main"]


def run_side_by_side(xyz: np.ndarray, t: np.ndarray, frames: int, cfgs: dict[str, RowsConfig]) -> dict[str, dict]:
    """Each configuration's detector on the same cloud, frames interleaved (same machine load)."""
    dets = {k: RowDetector(c) for k, c in cfgs.items()}
    for det in dets.values():
        det.detect(xyz, t, 0.0)  # warm caches (ray grids)
    total: dict[str, list[float]] = {k: [] for k in dets}
    steps: dict[str, dict[str, list[float]]] = {k: {} for k in dets}
    last = {}
    for k in range(frames):
        for name, det in dets.items():
            t0 = time.perf_counter()
            last[name] = det.detect(xyz, t, float(k + 1))
            total[name].append((time.perf_counter() - t0) * 1e3)
            for step, ms in det.last_step_ms.items():
                steps[name].setdefault(step, []).append(ms)
    return {name: {
        "points": int(xyz.shape[0]),
        "kept_voxels": last[name].n_points,
        "status": last[name].status.value,
        "median_ms": round(float(np.median(total[name])), 3),
        "p95_ms": round(float(np.percentile(total[name], 95)), 3),
        "min_ms": round(float(np.min(total[name])), 3),
        "steps_median_ms": {k: round(float(np.median(v)), 3) for k, v in steps[name].items()},
    } for name in dets}


def low_obstacle_cost(xyz: np.ndarray, t: np.ndarray, frames: int) -> dict:
    """Median ms per frame with ``obstacle_low`` off and on, interleaved (same load for both)."""
    off, on = RowDetector(RowsConfig(obstacle_low=False)), RowDetector(RowsConfig())
    off.detect(xyz, t, 0.0)
    on.detect(xyz, t, 0.0)
    ms: dict[str, list[float]] = {"off": [], "on": []}
    n_obs = 0
    for k in range(frames):
        for name, det in (("off", off), ("on", on)):
            t0 = time.perf_counter()
            res = det.detect(xyz, t, float(k))
            ms[name].append((time.perf_counter() - t0) * 1e3)
            n_obs = res.obstacles.shape[0] if name == "on" else n_obs
    med = {k: float(np.median(v)) for k, v in ms.items()}
    return {"off_median_ms": round(med["off"], 3), "on_median_ms": round(med["on"], 3),
            "added_ms": round(med["on"] - med["off"], 3), "obstacles_on": int(n_obs), "target_added_ms": 1.0}


def vegetation_mask_ms(frames: int) -> float:
    from rowbag.perceive.vegetation import exg_mask

    rgb = np.random.default_rng(0).integers(0, 256, (480, 640, 3), np.uint8)
    ms = []
    for _ in range(frames):
        t0 = time.perf_counter()
        exg_mask(rgb, 0.08, 60.0)
        ms.append((time.perf_counter() - t0) * 1e3)
    return round(float(np.median(ms)), 3)


def open3d_reduce(xyz: np.ndarray, t: np.ndarray, cfg: RowsConfig) -> dict[str, float]:
    """One frame of steps 2-6 with open3d: ms per step."""
    from rowbag.o3d import o3d

    ms: dict[str, float] = {}
    t0 = time.perf_counter()
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz.astype(np.float64)))
    pc.transform(t)
    t1 = time.perf_counter()
    down = pc.voxel_down_sample(cfg.voxel_size)
    t2 = time.perf_counter()
    box = o3d.geometry.AxisAlignedBoundingBox([cfg.min_x, -cfg.max_lateral, cfg.min_height],
                                              [cfg.max_range, cfg.max_lateral, cfg.max_height])
    crop = down.crop(box)
    t3 = time.perf_counter()
    crop.remove_statistical_outlier(nb_neighbors=cfg.outlier_neighbors, std_ratio=cfg.outlier_std_ratio)
    t4 = time.perf_counter()
    ms.update(transform=(t1 - t0) * 1e3, voxel_down_sample=(t2 - t1) * 1e3, crop=(t3 - t2) * 1e3,
              statistical_outliers=(t4 - t3) * 1e3, total=(t4 - t0) * 1e3)
    return ms


def run_open3d(xyz: np.ndarray, t: np.ndarray, frames: int, cfg: RowsConfig) -> dict:
    steps: dict[str, list[float]] = {}
    for _ in range(frames):
        for k, v in open3d_reduce(xyz, t, cfg).items():
            steps.setdefault(k, []).append(v)
    return {k: round(float(np.median(v)), 3) for k, v in steps.items()}


# the default (row tracking, points behind the sensor too) beside the thesis' per-frame pipeline
# on the same crop, and beside rowbag's configuration before row tracking (ahead of the sensor only)
SIDE_BY_SIDE = {"tracking_off": {"tracking": "off"}, "before_tracking": {"tracking": "off", "min_x": 0.0}}


def compare(xyz: np.ndarray, t: np.ndarray, frames: int, cfg: RowsConfig, o3d_frames: int) -> dict:
    runs = run_side_by_side(xyz, t, frames, {"default": cfg, **{k: dataclasses.replace(cfg, **v)
                                                                for k, v in SIDE_BY_SIDE.items()}})
    ours = runs.pop("default")
    for name, r in runs.items():
        ours[name] = {k: r[k] for k in ("median_ms", "p95_ms", "status")}
        ours[f"default_over_{name}"] = round(ours["median_ms"] / r["median_ms"], 3)
    o3d_steps = run_open3d(xyz, t, o3d_frames, cfg)
    with_o3d_outliers = run(xyz, t, o3d_frames, dataclasses.replace(cfg, outlier_method="open3d"))
    ours_reduce = ours["steps_median_ms"]["voxel_crop"] + ours["steps_median_ms"]["outliers"]
    ours["open3d_reduce_ms"] = o3d_steps
    ours["open3d_over_rowbag_reduce"] = round(o3d_steps["total"] / ours_reduce, 1)
    ours["detect_with_open3d_outliers"] = {k: with_o3d_outliers[k] for k in ("median_ms", "p95_ms", "status")}
    return ours


def _into_lane(got: Line, want: Line, side: str, x: float = 2.5) -> float:
    d = (got.y(x) - want.y(x)) / float(np.hypot(1.0, want.a))
    return -d if side == "left" else d


def border_bias(sensor: str, noise: float) -> dict[str, float]:
    """Mean signed border error (mm, + into the lane) over ``BIAS_POSES``, one frame each."""
    errors: dict[str, list[float]] = {"left": [], "right": []}
    make = d435_cloud if sensor == "d435" else vlp16_cloud
    for offset, yaw in BIAS_POSES:
        scene = vineyard(width=2.5, offset=offset, yaw_deg=yaw)
        xyz, t = make(scene, noise=noise)
        res = RowDetector(RowsConfig()).detect(xyz, t, 0.0)
        if res.left is None or res.right is None:
            raise SystemExit(f"border bias: no lines for {sensor} at offset {offset}, yaw {yaw}")
        errors["left"].append(_into_lane(res.left, scene.left, "left"))
        errors["right"].append(_into_lane(res.right, scene.right, "right"))
    return {side: round(1e3 * float(np.mean(v)), 2) + 0.0 for side, v in errors.items()}  # no -0.0


def _median_ms(f, frames: int) -> float:
    f()
    ms = []
    for _ in range(frames):
        t0 = time.perf_counter()
        f()
        ms.append((time.perf_counter() - t0) * 1e3)
    return round(float(np.median(ms)), 4)


def library_vs_ours(xyz: np.ndarray, t: np.ndarray, frames: int) -> dict[str, dict[str, float]]:
    """Median ms of a library call and of the path row detection takes instead, same data."""
    from rowbag.perceive import lines, obstacles, reduce
    from rowbag.perceive.grid import occupancy_grid

    cfg = RowsConfig()
    det = RowDetector(cfg)
    box = det.box
    reduced = det.reduce_cloud(xyz, t)
    index, xy = reduced.index, reduced.xy
    mask = det._crop_mask(index)
    idx = np.flatnonzero(mask)
    dist = np.abs(xy[:, 1] - 1.2).astype(np.float32)
    extent, rise = obstacles.cells_for(cfg.obstacle_min_extent, box.resolution), obstacles.cells_for(cfg.obstacle_min_rise, box.resolution)

    def with_stats() -> None:
        cv2.connectedComponentsWithStats(occupancy_grid(index, box.shape), connectivity=8, ltype=cv2.CV_32S)

    units = reduce.voxel_units(xyz, t, 1.0, box)
    keys = reduce._split_footprint(units, box, reduce._footprint_key(box)).outside_key  # the ground under the box
    q = units.reshape(-1, 3)
    inside = cv2.inRange(units.astype(np.int32), (reduce._OFFSET,) * 3, tuple(reduce._OFFSET + n - 1 for n in box.shape)).ravel() != 0
    pairs = {
        "rows_by_mask": (lambda: xy[mask], lambda: np.compress(mask, xy, axis=0)),
        "rows_by_index": (lambda: xy[idx], lambda: np.take(xy, idx, axis=0)),
        "median": (lambda: np.median(dist), lambda: lines.median(dist)),
        "solid_bodies": (with_stats, lambda: obstacles.solid_bodies(index, box.shape, extent, rise)),
        "distinct_outside": (lambda: np.sort(keys), lambda: reduce._distinct(keys.copy())),
        "inside_points": (lambda: [q[:, k][inside] for k in range(2)], lambda: reduce._points(q, inside)),
    }
    return {name: {"library": _median_ms(a, frames), "ours": _median_ms(b, frames)} for name, (a, b) in pairs.items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--open3d-frames", type=int, default=10, help="frames for the (slow) open3d timings")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    scene = vineyard(width=2.5, offset=0.2, yaw_deg=4.0, canopy_z=2.2,
                     boxes=(Box((2.5, 0.2, 0.0), (2.8, 0.6, 0.8)),))
    d435, cam = d435_cloud(scene)
    vlp, lidar = vlp16_cloud(scene)
    cfg = RowsConfig()
    load_before = os.getloadavg()
    out = {
        "one_core": True,
        "d435": compare(d435, cam, args.frames, cfg, args.open3d_frames),
        "vlp16": compare(vlp, lidar, args.frames, cfg, args.open3d_frames),
        "targets_ms": {"d435": 7.0, "vlp16": 2.5},
        "low_obstacles": {"d435": low_obstacle_cost(d435, cam, args.frames),
                          "vlp16": low_obstacle_cost(vlp, lidar, args.frames)},
        "vegetation_mask_ms": {"exg_640x480": vegetation_mask_ms(args.frames), "target": 2.0},
        "library_vs_ours_ms": library_vs_ours(d435, cam, args.frames),
        "border_bias_mm": {
            sensor: {f"noise_{noise:g}m": border_bias(sensor, noise) for noise in (0.0, 0.01)}
            for sensor in ("d435", "vlp16")
        },
        "load_average": {"before": [round(x, 2) for x in load_before], "after": [round(x, 2) for x in os.getloadavg()]},
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

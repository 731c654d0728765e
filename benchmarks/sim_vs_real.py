"""How the simulator's clouds compare with real ones: canopy-face statistics. Prints JSON.

    python benchmarks/sim_vs_real.py [--frames 10]

For the real LFuji VLP-16 frames (../shared/field/lfuji, skipped when absent) and for simulated
VLP-16 and D435 frames of rowbag's straight world (``rowbag.sim``; default settings, and
``REAL_LIKE``: the simulator's knobs set towards the real canopy) and of its bare-tree orchard,
per frame, medians printed:

- ``face_density_per_m2``: kept voxels of the row detector's crop band within 0.3 m of each
  border line, per m² of canopy face seen (x extent of the border x crop height);
- ``edge_sigma_m``: robust residual scale of the lane-facing border points about their line
  (how rough the canopy edge looks);
- ``gap_fraction``: grid rows between the first and last border point without one;
- ``stray_fraction``: kept voxels in the corridor more than 0.3 m inside both border lines;
- ``border_x_span_m``: how much row each border covers along x.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rowbag.config import RowsConfig, SimConfig  # noqa: E402
from rowbag.perceive import RowDetector  # noqa: E402
from rowbag.perceive.lines import robust_fit  # noqa: E402

LFUJI = Path(__file__).resolve().parents[2] / "shared" / "field" / "lfuji" / "lfuji_vlp16.mcap"
BAND = 0.3  # m either side of a border line that counts as its canopy face


def frame_stats(det: RowDetector, xyz: np.ndarray, t: np.ndarray, k: int) -> dict | None:
    cfg = det.cfg
    res = det.detect(xyz, t, 0.1 * k, debug=True)
    d = res.debug
    if res.left is None or res.right is None or d is None or d.kept_points is None:
        return None
    kept = d.kept_points
    crop = kept[kept[:, 2] >= cfg.crop_min_height]
    x, y = crop[:, 0].astype(np.float64), crop[:, 1].astype(np.float64)
    out: dict[str, list[float]] = {k: [] for k in ("face_density_per_m2", "edge_sigma_m", "gap_fraction", "border_x_span_m")}
    inside = np.ones(x.size, bool)
    for line, pts, sign in ((res.left, d.left_border, 1.0), (res.right, d.right_border, -1.0)):
        dist = (y - (line.a * x + line.b)) / math.hypot(1.0, line.a)  # + left of the line
        inside &= (-sign * dist) > BAND
        if pts is None or pts.shape[0] < 6:
            continue
        span = float(np.ptp(pts[:, 0]))
        face = np.abs(dist) <= BAND
        height = cfg.max_height - cfg.crop_min_height
        out["face_density_per_m2"].append(face.sum() / max(span * height, 1e-6))
        fit = robust_fit(pts[:, 0], pts[:, 1], np.ones(pts.shape[0]), 1e-3)
        out["edge_sigma_m"].append(fit.sigma)
        rows = np.unique(np.floor(pts[:, 0] / cfg.voxel_size))
        out["gap_fraction"].append(1.0 - rows.size / (rows.max() - rows.min() + 1))
        out["border_x_span_m"].append(span)
    stats = {k: float(np.mean(v)) for k, v in out.items() if v}
    stats["stray_fraction"] = float(inside.mean()) if x.size else 0.0
    return stats


def summarise(frames: list[dict]) -> dict:
    keys = sorted({k for f in frames for k in f})
    return {"frames": len(frames), **{k: round(float(np.median([f[k] for f in frames if k in f])), 4) for k in keys}}


def real_frames(limit: int) -> list[tuple[np.ndarray, np.ndarray]]:
    from benchmarks.real_rows import bag_clouds
    from rowbag.config import Config

    clouds, t = bag_clouds(LFUJI, Config())
    return [(xyz, t) for _, xyz in clouds[:limit]]


from rowbag.sim.world import REAL_LIKE  # noqa: E402


def sim_frames(sensor: str, limit: int, world_kind: str = "straight", **overrides) -> list[tuple[np.ndarray, np.ndarray]]:
    from rowbag.sim import sensors as sim_sensors
    from rowbag.sim import world as sim_world
    from rowbag.types import Pose2D

    cfg = dataclasses.replace(SimConfig(), **overrides)
    world = sim_world.build_world(world_kind, cfg, 0, targets=0)
    p = world.lane.polyline
    d = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    rng = np.random.default_rng(0)
    out = []
    for k in range(limit):
        at = p[0] + (4.0 + 0.04 * k) * d
        base = sim_sensors.base_to_world(world, Pose2D(float(at[0]), float(at[1]), float(math.atan2(d[1], d[0]))))
        if sensor == "vlp16":
            frame = sim_sensors.Vlp16(cfg, world, rng).scan(0.1 * k, base)
        else:
            frame = sim_sensors.rgbd_to_cloud(sim_sensors.RgbdCamera(sim_sensors.D435, cfg, world, rng).render(0.1 * k, base))
        out.append((np.asarray(frame.cloud.xyz, np.float32), frame.sensor_to_base))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=10)
    args = ap.parse_args()
    sources = {"sim_straight_vlp16": lambda: sim_frames("vlp16", args.frames),
               "sim_straight_d435": lambda: sim_frames("d435", args.frames),
               "sim_real_like_vlp16": lambda: sim_frames("vlp16", args.frames, **REAL_LIKE),
               "sim_real_like_d435": lambda: sim_frames("d435", args.frames, **REAL_LIKE),
               "sim_orchard_vlp16": lambda: sim_frames("vlp16", args.frames, "orchard")}
    report: dict = {}
    if LFUJI.exists():
        sources = {"real_lfuji_vlp16": lambda: real_frames(args.frames), **sources}
    else:
        report["real_lfuji_vlp16"] = {"skipped": f"{LFUJI} not found"}
    for name, make in sources.items():
        det = RowDetector(RowsConfig())
        stats = [s for k, (xyz, t) in enumerate(make()) if (s := frame_stats(det, xyz, t, k)) is not None]
        report[name] = summarise(stats)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

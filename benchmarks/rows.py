"""Row detection speed (issue 4): median / p95 ms per frame and per step, one core.

    /work/venv/bin/python benchmarks/rows.py [--frames 60]

Clouds: a 640x480 D435-like depth frame under a pergola canopy (every pixel returns, 307k points)
and a VLP-16 scan (16 x 1800 rays, ~27k returns) of the same synthetic vineyard. Prints JSON.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: open3d / OpenBLAS

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rowbag.config import RowsConfig  # noqa: E402
from rowbag.perceive import RowDetector  # noqa: E402
from tests.synthetic_rows import Box, d435_cloud, vineyard, vlp16_cloud  # noqa: E402


def run(xyz: np.ndarray, t: np.ndarray, frames: int, cfg: RowsConfig) -> dict:
    det = RowDetector(cfg)
    det.detect(xyz, t, 0.0)  # warm caches (ray grids)
    total, steps = [], {}
    for k in range(frames):
        t0 = time.perf_counter()
        res = det.detect(xyz, t, float(k))
        total.append((time.perf_counter() - t0) * 1e3)
        for name, ms in det.last_step_ms.items():
            steps.setdefault(name, []).append(ms)
    return {
        "points": int(xyz.shape[0]),
        "kept_voxels": res.n_points,
        "status": res.status.value,
        "median_ms": round(float(np.median(total)), 3),
        "p95_ms": round(float(np.percentile(total, 95)), 3),
        "min_ms": round(float(np.min(total)), 3),
        "steps_median_ms": {k: round(float(np.median(v)), 3) for k, v in steps.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    scene = vineyard(width=2.5, offset=0.2, yaw_deg=4.0, canopy_z=2.2,
                     boxes=(Box((2.5, 0.2, 0.0), (2.8, 0.6, 0.8)),))
    d435, cam = d435_cloud(scene)
    vlp, lidar = vlp16_cloud(scene)
    cfg = RowsConfig()
    out = {
        "one_core": True,
        "d435": run(d435, cam, args.frames, cfg),
        "vlp16": run(vlp, lidar, args.frames, cfg),
        "targets_ms": {"d435": 10.0, "vlp16": 3.0},
        "load_average": os.getloadavg()[0],
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

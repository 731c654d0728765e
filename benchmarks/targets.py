"""Target benchmark: milliseconds per 640x480 RGB-D frame for detection + tracking.

A rover drives a straight row past three orange fruit boxes and a blue one (ray-cast frames from
tests/synthetic_rgbd.py, D435 field of view). Every frame is rendered first; then each frame is
timed through TargetDetector.detect (HSV mask → depth cloud → voxel grid → DBSCAN → closest box)
and TargetTracker.update. Prints JSON: median / p90 / max ms for frames with a box in view and
for frames without, and the detection / truncated-view / label counts.

    python benchmarks/targets.py [--frames 120] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rowbag.config import TargetsConfig  # noqa: E402
from rowbag.mission.targets import TargetDetector  # noqa: E402
from rowbag.mission.tracker import TargetTracker  # noqa: E402
from rowbag.types import Pose2D  # noqa: E402
from tests.synthetic_rgbd import BLUE, CAM_TO_BASE, Box, Scene, intrinsics  # noqa: E402

FRUIT = (0.6, 0.4, 0.3)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cfg = TargetsConfig()
    intr = intrinsics(640, 480)
    scene = Scene([Box((4.0, 1.05, 0.15), FRUIT), Box((8.0, -1.05, 0.15), FRUIT), Box((12.0, 1.05, 0.15), FRUIT), Box((6.0, 1.05, 0.15), FRUIT, BLUE)])
    xs = np.linspace(0.0, 12.0, args.frames)
    frames = [scene.render(Pose2D(float(x), 0.0, 0.0), intr, 0.1 * i) for i, x in enumerate(xs)]
    detector = TargetDetector(cfg)
    with_box: list[float] = []
    without: list[float] = []
    n_det = n_cut = n_labels = 0
    for _ in range(args.repeats):
        tracker = TargetTracker(cfg)
        n_det = n_cut = 0
        for (rgb, depth), x in zip(frames, xs):
            t0 = time.perf_counter()
            det = detector.detect(rgb, depth, intr, CAM_TO_BASE, Pose2D(float(x), 0.0, 0.0))
            if det is not None:
                tracker.update(det)
            ms = (time.perf_counter() - t0) * 1e3
            (with_box if det is not None else without).append(ms)
            n_det += det is not None
            n_cut += det is not None and det.truncated
        n_labels = len(tracker.targets)

    def stats(v: list[float]) -> dict[str, float]:
        return {"median_ms": round(float(np.median(v)), 3), "p90_ms": round(float(np.percentile(v, 90)), 3), "max_ms": round(max(v), 3), "n": len(v)} if v else {"n": 0}

    print(json.dumps({
        "benchmark": "targets",
        "image": "640x480",
        "frames": args.frames,
        "repeats": args.repeats,
        "detections_per_run": n_det,
        "truncated_per_run": n_cut,
        "labels": n_labels,
        "frames_with_target": stats(with_box),
        "frames_without_target": stats(without),
        "all_frames": stats(with_box + without),
    }, indent=2))


if __name__ == "__main__":
    main()

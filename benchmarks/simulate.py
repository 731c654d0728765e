"""Simulator throughput: simulated seconds per wall second (real-time factor) of `rowbag simulate`.

    /work/venv/bin/python benchmarks/simulate.py [--duration 6] [--repeats 3]

Cases (scripted driver, straight world, MCAP written to a temp dir, world build included):
- ``d435_full``: D435 at the full 640x360 aligned stream, 15 Hz, images + cloud (the real rate);
- ``d435_sample``: the sample-corpus settings (160x90 images, 80x45 cloud, 5 Hz, jpeg colour);
- ``vlp16_full``: VLP-16 at 0.2 deg azimuth, 10 Hz (28,800 rays per scan);
- ``vlp16_sample``: 2 deg azimuth, 5 Hz.
Medians over ``--repeats``; ``realtime_factor`` > 1 means faster than real time. Prints JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
from pathlib import Path

from rowbag.config import Config, SimConfig
from rowbag.sim.simulate import SimOptions, simulate

CASES = {
    "d435_full": (SimOptions(sensor="d435", image_mode="both", decimation=1, sensor_rate=15.0), {}),
    "d435_sample": (SimOptions(sensor="d435", image_mode="both", decimation=4, cloud_stride=2, sensor_rate=5.0, compressed=True), {}),
    "vlp16_full": (SimOptions(sensor="vlp16", rover="husky"), {"lidar_azimuth_res": 0.2, "lidar_rate": 10.0}),
    "vlp16_sample": (SimOptions(sensor="vlp16", rover="husky", sensor_rate=5.0), {"lidar_azimuth_res": 2.0}),
}


def run_case(opts: SimOptions, sim: dict, duration: float, repeats: int, tmp: Path) -> dict:
    cfg = Config(sim=SimConfig(**sim))
    opts = dataclasses.replace(opts, duration=duration)
    walls, size = [], 0
    for i in range(repeats):
        out = tmp / f"run{i}.mcap"
        t0 = time.perf_counter()
        simulate(opts, cfg, out)
        walls.append(time.perf_counter() - t0)
        size = out.stat().st_size
    wall = statistics.median(walls)
    return {"sim_seconds": duration, "wall_s_median": round(wall, 3), "realtime_factor": round(duration / wall, 2),
            "mcap_mb_per_sim_s": round(size / 1e6 / duration, 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        results = {name: run_case(o, s, args.duration, args.repeats, Path(tmp)) for name, (o, s) in CASES.items()}
    print(json.dumps({"benchmark": "simulate", "repeats": args.repeats, "cases": results}, indent=2))


if __name__ == "__main__":
    main()

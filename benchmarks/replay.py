"""End-to-end replay benchmark: throughput as a multiple of real time for a simulated D435 bag
(15 Hz) and VLP-16 bag (10 Hz), and peak RSS of replaying a 1-minute and a 10-minute bag (memory
must not grow with the bag's length). Each replay runs in its own process; prints one JSON
document on stdout.

    /work/venv/bin/python benchmarks/replay.py [--seconds 60] [--long-seconds 600] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def simulate_bag(path: Path, sensor: str, seconds: float, rate: float | None) -> Path:
    from rowbag.config import Config
    from rowbag.sim.simulate import SimOptions, simulate

    if not path.exists():
        simulate(SimOptions(world="straight", sensor=sensor, duration=seconds, image_mode="cloud", targets=0,
                            sensor_rate=rate), Config(), path)
    return path


def child(bag: str, out: str) -> None:
    """Replay one bag; print wall time, frames, real-time factor and this process's peak RSS."""
    from rowbag.config import Config
    from rowbag.replay import replay_bag

    t = time.perf_counter()
    s = replay_bag(Path(bag), Path(out), Config(), progress=False, timings=True)
    total = time.perf_counter() - t
    print(json.dumps({
        "frames": s["frames"], "bag_s": s["bag"]["duration_s"],
        "realtime_factor": s["timing"]["realtime_factor"], "loop_wall_s": s["timing"]["wall_s"],
        "total_wall_s": round(total, 3), "stage_median_ms": s["timing"]["stage_median_ms"],
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
    }))


def run_child(bag: Path, out: Path) -> dict:
    r = subprocess.run([sys.executable, __file__, "--child", str(bag), str(out)], capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--long-seconds", type=float, default=600.0)
    ap.add_argument("--memory-rate", type=float, default=5.0, help="camera Hz of the memory bags")
    ap.add_argument("--keep", type=Path, default=None, help="keep / reuse the simulated bags here")
    ap.add_argument("--child", nargs=2, metavar=("BAG", "OUT"))
    a = ap.parse_args()
    if a.child:
        child(*a.child)
        return
    with tempfile.TemporaryDirectory() as tmp:
        d = a.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        bags = {
            "d435_15hz": simulate_bag(d / f"d435_{a.seconds:g}s.mcap", "d435", a.seconds, 15.0),
            "vlp16_10hz": simulate_bag(d / f"vlp16_{a.seconds:g}s.mcap", "vlp16", a.seconds, 10.0),
            "memory_short": simulate_bag(d / f"mem_{a.seconds:g}s.mcap", "d435", a.seconds, a.memory_rate),
            "memory_long": simulate_bag(d / f"mem_{a.long_seconds:g}s.mcap", "d435", a.long_seconds, a.memory_rate),
        }
        results = {name: run_child(bag, d / f"out_{name}") for name, bag in bags.items()}
    short, long_ = results["memory_short"]["peak_rss_mb"], results["memory_long"]["peak_rss_mb"]
    print(json.dumps({
        "results": results,
        "d435_realtime_factor": results["d435_15hz"]["realtime_factor"],
        "vlp16_realtime_factor": results["vlp16_10hz"]["realtime_factor"],
        "peak_rss_mb_short": short, "peak_rss_mb_long": long_,
        "rss_ratio_long_over_short": round(long_ / short, 3),
    }, indent=2))


if __name__ == "__main__":
    main()

"""Many small bags on the local process pool and on a local Ray instance: wall time, bags/min,
Ray's overhead per task and peak memory, printed as JSON.

    PYTHONPATH=. python benchmarks/fleet.py [--sizes 8 32] [--seconds 2] [--cpus 2]

Bags: synthetic 10 Hz LIDAR row bags (``tests.test_replay.write_row_bag``), ``--seconds`` long.
Each size is replayed with ``--executor local`` (a fresh process pool per run, as the command
does) and ``--executor ray`` (one Ray instance started once, ``--cpus`` CPUs; its start-up is
reported apart, and its workers stay warm between runs as on a cluster). Ray's overhead per task
is measured with empty tasks. Peak memory: the driver's max RSS and the largest worker max RSS
reported by the bags' rows. The outputs of the two executors are checked to be identical.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def make_bags(root: Path, n: int, seconds: float) -> Path:
    from tests.test_replay import write_row_bag

    for i in range(n):
        d = root / f"day{i % 2}" / f"robot{i % 4}"
        d.mkdir(parents=True, exist_ok=True)
        write_row_bag(d / f"run{i:03d}.mcap", offset=0.05 * ((i % 7) - 3), seconds=seconds, seed=i)
    return root


def replay(bags: Path, out: Path, kind: str, cpus: int) -> dict:
    from rowbag.config import Config
    from rowbag.fleet.executor import ExecutorSettings
    from rowbag.fleet.run import replay_fleet

    t0 = time.perf_counter()
    result = replay_fleet([bags], out, Config(), ExecutorSettings(kind=kind, jobs=cpus), timings=False, mcap=False)
    wall = time.perf_counter() - t0
    rows = result.rows
    assert not result.failed, result.failed
    return {"wall_s": round(wall, 2), "bags_per_min": round(60 * len(rows) / wall, 1),
            "median_bag_s": round(sorted(r["duration_s"] for r in rows)[len(rows) // 2], 2),
            "worker_peak_rss_mb": round(max(r["worker_peak_rss_mb"] for r in rows), 1)}


def same_outputs(a: Path, b: Path) -> bool:
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.name in ("frames.csv", "events.jsonl"))
    return bool(files) and all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


def ray_task_overhead_ms(ray, n: int = 200) -> float:
    @ray.remote(num_cpus=1)
    def noop(x: int) -> int:
        return x

    ray.get([noop.remote(i) for i in range(20)])  # warm
    t0 = time.perf_counter()
    ray.get([noop.remote(i) for i in range(n)])
    return round(1000 * (time.perf_counter() - t0) / n, 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 32])
    ap.add_argument("--seconds", type=float, default=2.0, help="length of each bag (s)")
    ap.add_argument("--cpus", type=int, default=2, help="local processes / Ray CPUs")
    args = ap.parse_args()
    import ray

    from rowbag import verbosity

    verbosity.set_level(verbosity.QUIET)  # JSON only

    out: dict = {"machine": {"cpus": os.cpu_count(), "loadavg_start": open("/proc/loadavg").read().split()[:3]},
                 "bag_seconds": args.seconds, "cpus": args.cpus, "runs": []}
    with tempfile.TemporaryDirectory(prefix="rowbag-fleet-bench-") as tmp:
        t0 = time.perf_counter()
        ray.init(num_cpus=args.cpus, include_dashboard=False, log_to_driver=False, configure_logging=False)
        out["ray_init_s"] = round(time.perf_counter() - t0, 2)
        out["ray_task_overhead_ms"] = ray_task_overhead_ms(ray)
        for n in args.sizes:
            bags = make_bags(Path(tmp) / f"bags{n}", n, args.seconds)
            run = {"bags": n, "bag_mb": round(sum(p.stat().st_size for p in bags.rglob("*.mcap")) / 1e6 / n, 2)}
            for kind in ("local", "ray"):
                run[kind] = replay(bags, Path(tmp) / f"out{n}-{kind}", kind, args.cpus)
            run["ray_overhead_per_bag_s"] = round((run["ray"]["wall_s"] - run["local"]["wall_s"]) / n, 3)
            run["outputs_identical"] = same_outputs(Path(tmp) / f"out{n}-local", Path(tmp) / f"out{n}-ray")
            out["runs"].append(run)
        ray.shutdown()
    out["driver_peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    out["local_children_peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, 1)
    out["machine"]["loadavg_end"] = open("/proc/loadavg").read().split()[:3]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

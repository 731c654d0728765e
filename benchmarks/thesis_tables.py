"""The full ``rowbag bench`` matrix (thesis tables 6.5-6.8 in closed loop, NMPC vs SegMin).

    /work/venv/bin/python benchmarks/thesis_tables.py [--seeds 5] [--jobs 2] [-o OUTDIR]

Same code as ``rowbag bench`` (rowbag.bench). Prints the JSON summary (table rows, target
approach, checks, wall time) and writes OUTDIR/bench.json and OUTDIR/bench.md. The riseholme world
uses ../shared/field/riseholme/vines_latlon.csv when it exists and is skipped otherwise.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rowbag import bench
from rowbag.config import Config

VINES = Path(__file__).resolve().parents[2] / "shared" / "field" / "riseholme" / "vines_latlon.csv"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--row-length", type=float, default=bench.FULL_ROW_LENGTH)
    ap.add_argument("--reduced", action="store_true")
    ap.add_argument("-o", "--output", type=Path, default=Path("bench_out"))
    a = ap.parse_args()
    worlds = [w for w in bench.WORLDS if w != "riseholme" or VINES.is_file()]
    cases = bench.build_matrix(seeds=a.seeds, row_length=a.row_length, reduced=a.reduced, worlds=worlds)
    doc = bench.run_bench(cases, a.output, Config(), jobs=a.jobs, vines_csv=VINES if VINES.is_file() else None)
    summary = {k: doc[k] for k in ("runs", "wall_s", "targets", "checks")}
    summary["table"] = [{k: r[k] for k in ("controller", "world", "sensor", "lane", "runs", "completed", "collisions",
                                          "min_clearance", *bench.METRICS)} for r in doc["table"]]
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()

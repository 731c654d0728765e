"""Bag reading benchmark: scan throughput and PointCloud2 decode against the memory-copy limit.

    /work/venv/bin/python benchmarks/read_bag.py [--clouds 150] [--repeats 15]

1. Writes a rover-like MCAP (zstd) in a temp dir: PointCloud2 (20k points, 16 B/point) at 10 Hz
   plus odometry 50 Hz, NavSatFix 5 Hz, cmd_vel 20 Hz. Scans it with ``Bag.messages()`` raw
   (decode=False) and decoded; reports messages/s and MB/s (serialised payload bytes).
2. Decodes a 640x480 organized RealSense-style cloud (x, y, z, packed rgb; point_step 32; 16 bytes
   of row padding; 20 % NaN) with ``pointcloud2_to_cloud`` and times ``np.frombuffer(...).copy()``
   of the same bytes. ``decode_vs_copy_throughput`` = copy time / decode time (1.0 = the limit).
Medians over ``--repeats``. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from rowbag.io import messages as M
from rowbag.io.decode import pointcloud2_to_cloud
from rowbag.io.mcap_writer import McapWriter
from rowbag.io.reader import open_bag
from rowbag.types import Pose2D


def write_rover_bag(path: Path, clouds: int) -> int:
    rng = np.random.default_rng(0)
    cloud = M.point_cloud2(0.0, "lidar", rng.uniform(-20, 20, (20_000, 3)).astype(np.float32), intensity=rng.random(20_000))
    n = 0
    with McapWriter(path) as w:
        for i in range(clouds * 10):  # 100 Hz base tick
            t = 1.7e9 + i * 0.01
            if i % 10 == 0:
                w.write("/points", M.POINTCLOUD2, cloud, t)
                n += 1
            if i % 2 == 0:
                w.write("/odom", M.ODOMETRY, M.odometry(t, "odom", "base_link", Pose2D(i * 1e-3, 0, 0), 0.4, 0.0), t)
                n += 1
            if i % 20 == 0:
                w.write("/fix", M.NAV_SAT_FIX, M.nav_sat_fix(t, "gps", 53.2, -0.5, 10.0, 2), t)
                n += 1
            if i % 5 == 0:
                w.write("/cmd_vel", M.TWIST, M.twist(0.4, 0.0), t)
                n += 1
    return n


def scan(path: Path, decode: bool) -> tuple[float, int, int]:
    t0 = time.perf_counter()
    count = nbytes = 0
    with open_bag(path) as bag:
        for m in bag.messages(decode=decode):
            count += 1
            nbytes += len(m.msg) if not decode else 0
    return time.perf_counter() - t0, count, nbytes


def realsense_640x480() -> object:
    rng = np.random.default_rng(1)
    h, w = 480, 640
    dt = np.dtype({"names": ["x", "y", "z", "rgb"], "formats": ["<f4", "<f4", "<f4", "<u4"],
                   "offsets": [0, 4, 8, 16], "itemsize": 32})
    pts = np.zeros(h * w, dt)
    xyz = rng.uniform(0.2, 6.0, (h * w, 3)).astype(np.float32)
    xyz[rng.random(h * w) < 0.2] = np.nan
    pts["x"], pts["y"], pts["z"] = xyz.T
    pts["rgb"] = rng.integers(0, 2**24, h * w)
    return M.point_cloud2_from_array(0.0, "camera_color_optical_frame", pts, height=h, row_padding=16)


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clouds", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "rover.mcap"
        n_written = write_rover_bag(path, args.clouds)
        file_mb = path.stat().st_size / 1e6
        raw_s, count, payload = scan(path, decode=False)
        dec_s, dcount, _ = scan(path, decode=True)
    assert count == dcount == n_written
    msg = realsense_640x480()
    data = msg.data
    decode_s = median_time(lambda: pointcloud2_to_cloud(msg), args.repeats)
    copy_s = median_time(lambda: np.frombuffer(data, np.uint8).copy(), args.repeats)
    cloud = pointcloud2_to_cloud(msg)
    print(json.dumps({
        "scan": {
            "messages": count, "file_mb": round(file_mb, 2), "payload_mb": round(payload / 1e6, 2),
            "raw_messages_per_s": round(count / raw_s), "raw_payload_mb_per_s": round(payload / 1e6 / raw_s, 1),
            "decoded_messages_per_s": round(count / dec_s), "decoded_payload_mb_per_s": round(payload / 1e6 / dec_s, 1),
        },
        "pointcloud2_640x480": {
            "bytes": int(data.size), "points_in": 640 * 480, "points_out": int(cloud.xyz.shape[0]),
            "decode_ms_median": round(decode_s * 1e3, 3), "frombuffer_copy_ms_median": round(copy_s * 1e3, 3),
            "decode_mb_per_s": round(data.size / 1e6 / decode_s, 1), "copy_mb_per_s": round(data.size / 1e6 / copy_s, 1),
            "decode_vs_copy_throughput": round(copy_s / decode_s, 3),
        },
        "repeats": args.repeats,
    }, indent=2))


if __name__ == "__main__":
    main()

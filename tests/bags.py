"""Tiny bags of every supported format, for tests (any engineer's).

    from tests.bags import rover_messages, write_bag
    path = write_bag(tmp_path / "run", "rosbag2-db3", rover_messages())

A message list is ``[(topic, msgtype, msg, log_time_s), ...]`` of ROS 2 message objects (see
``rowbag.io.messages``); ROS 1 writers convert them. ``velodyne_cloud`` and ``realsense_cloud``
build the awkward PointCloud2 layouts together with the values a decoder must return.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rowbag.io import messages as M
from rowbag.io.mcap_writer import McapWriter, to_nanoseconds
from rowbag.io.typestore import convert, ros1_store, ros2_store
from rowbag.types import CameraIntrinsics, Pose2D, Transform

Message = tuple[str, str, Any, float]
FORMATS = ("mcap-ros2", "mcap-ros1", "rosbag2-db3", "rosbag2-mcap", "rosbag2-db3-split", "rosbag2-mcap-split", "rosbag1")
T0 = 1_700_000_000.0  # epoch seconds of the first message in generated bags
INTRINSICS = CameraIntrinsics(width=8, height=6, fx=5.0, fy=5.0, cx=4.0, cy=3.0, frame_id="camera_color_optical_frame")


# ----------------------------------------------------------------------------------- writers


def write_mcap(path: Path, msgs: Iterable[Message], encoding: str = "ros2", chunk_size: int = 1024 * 1024) -> Path:
    with McapWriter(path, encoding=encoding, chunk_size=chunk_size) as w:
        for topic, msgtype, msg, t in msgs:
            w.write(topic, msgtype, msg, t)
    return path


def write_rosbag2(path: Path, msgs: Iterable[Message], storage: str = "sqlite3", message_zstd: bool = False) -> Path:
    """``message_zstd``: each message compressed (``ros2 bag record --compression-mode message``)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.writer import CompressionFormat, CompressionMode

    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    store = ros2_store()
    w = Writer(path, version=9, storage_plugin=plugin)
    if message_zstd:
        w.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with w:
        conns: dict[tuple[str, str], Any] = {}
        for topic, msgtype, msg, t in msgs:
            if (topic, msgtype) not in conns:
                conns[(topic, msgtype)] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[(topic, msgtype)], to_nanoseconds(t), bytes(store.serialize_cdr(msg, msgtype)))
    return path


def write_split_rosbag2(path: Path, msgs: Sequence[Message], storage: str = "sqlite3", parts: int = 2) -> Path:
    """A ROS 2 bag split into ``parts`` storage files (as ``ros2 bag record --max-bag-size`` makes)."""
    msgs = sorted(msgs, key=lambda m: m[3])
    bounds = np.linspace(0, len(msgs), parts + 1).astype(int)
    path.mkdir(parents=True)
    metas = []
    for i in range(parts):
        part = path.parent / f".{path.name}_part{i}"
        write_rosbag2(part, msgs[bounds[i]:bounds[i + 1]], storage)
        meta = yaml.safe_load((part / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        src = part / meta["relative_file_paths"][0]
        dst = f"{path.name}_{i}{src.suffix}"
        shutil.move(src, path / dst)
        shutil.rmtree(part)
        meta["relative_file_paths"] = [dst]
        meta["files"][0]["path"] = dst
        metas.append(meta)
    merged = metas[0]
    start = min(m["starting_time"]["nanoseconds_since_epoch"] for m in metas)
    end = max(m["starting_time"]["nanoseconds_since_epoch"] + m["duration"]["nanoseconds"] for m in metas)
    merged["starting_time"]["nanoseconds_since_epoch"] = start
    merged["duration"]["nanoseconds"] = end - start
    merged["message_count"] = sum(m["message_count"] for m in metas)
    merged["relative_file_paths"] = [m["relative_file_paths"][0] for m in metas]
    merged["files"] = [m["files"][0] for m in metas]
    topics: dict[str, dict] = {}
    for m in metas:
        for t in m["topics_with_message_count"]:
            name = t["topic_metadata"]["name"]
            if name in topics:
                topics[name]["message_count"] += t["message_count"]
            else:
                topics[name] = dict(t)
    merged["topics_with_message_count"] = list(topics.values())
    (path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": merged}, sort_keys=False))
    return path


def write_rosbag1(path: Path, msgs: Iterable[Message], chunk_size: int | None = None, compression: str = "none") -> Path:
    """``chunk_size``: bytes of records per chunk (rosbags' default: 1 MiB); ``compression``:
    none, bz2 or lz4."""
    from rosbags.rosbag1 import Writer

    store = ros1_store()
    w = Writer(path)
    if chunk_size is not None:
        w.chunk_threshold = chunk_size
    if compression != "none":
        w.set_compression(Writer.CompressionFormat[compression.upper()])
    with w:
        conns: dict[tuple[str, str], Any] = {}
        for topic, msgtype, msg, t in msgs:
            if (topic, msgtype) not in conns:
                conns[(topic, msgtype)] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[(topic, msgtype)], to_nanoseconds(t), bytes(store.serialize_ros1(convert(msg, store), msgtype)))
    return path


def write_bag(path: Path, fmt: str, msgs: Sequence[Message]) -> Path:
    """Write ``msgs`` as ``fmt`` (one of FORMATS) at ``path`` (+ a suffix for files); returns the path."""
    path = Path(path)
    if fmt == "mcap-ros2":
        return write_mcap(path.with_suffix(".mcap"), msgs)
    if fmt == "mcap-ros1":
        return write_mcap(path.with_suffix(".mcap"), msgs, encoding="ros1")
    if fmt == "rosbag1":
        return write_rosbag1(path.with_suffix(".bag"), msgs)
    storage = "sqlite3" if "db3" in fmt else "mcap"
    if fmt.endswith("-split"):
        return write_split_rosbag2(path, msgs, storage)
    return write_rosbag2(path, msgs, storage)


# ---------------------------------------------------------------------------------- contents


def velodyne_cloud(stamp: float, n: int = 50, seed: int = 0) -> tuple[Any, dict[str, np.ndarray]]:
    """A padded, mixed-type, odd-offset layout: x, y, z float32 @0/4/8, intensity uint8 @12,
    ring uint16 @13, time float32 @15, point_step 22, plus 3 bytes of row padding. One NaN point."""
    rng = np.random.default_rng(seed)
    dt = np.dtype({"names": ["x", "y", "z", "intensity", "ring", "time"],
                   "formats": ["<f4", "<f4", "<f4", "u1", "<u2", "<f4"],
                   "offsets": [0, 4, 8, 12, 13, 15], "itemsize": 22})
    pts = np.zeros(n, dt)
    xyz = rng.uniform(-10, 10, (n, 3)).astype(np.float32)
    xyz[n // 2] = np.nan
    pts["x"], pts["y"], pts["z"] = xyz.T
    pts["intensity"] = rng.integers(0, 256, n)
    pts["ring"] = np.arange(n) % 16
    pts["time"] = np.linspace(0, 0.1, n)
    msg = M.point_cloud2_from_array(stamp, "velodyne", pts, row_padding=3)
    ok = np.isfinite(xyz).all(1)
    return msg, {"xyz": xyz[ok], "intensity": pts["intensity"][ok].astype(np.float32)}


def realsense_cloud(stamp: float, h: int = 6, w: int = 8, seed: int = 1, big_endian: bool = False,
                    float64: bool = False) -> tuple[Any, dict[str, np.ndarray]]:
    """An organized RealSense-style cloud: x, y, z, packed float32 rgb, NaN where no depth, rows
    padded by 8 bytes. ``big_endian`` / ``float64`` vary the encoding."""
    rng = np.random.default_rng(seed)
    o = ">" if big_endian else "<"
    f = o + ("f8" if float64 else "f4")
    s = np.dtype(f).itemsize
    dt = np.dtype({"names": ["x", "y", "z", "rgb"], "formats": [f, f, f, o + "u4"],
                   "offsets": [0, s, 2 * s, 4 * s if float64 else 16], "itemsize": 4 * s + 8 if float64 else 32})
    xyz = rng.uniform(0.2, 5, (h * w, 3))
    xyz[rng.random(h * w) < 0.25] = np.nan
    xyz[0] = np.inf
    rgb = rng.integers(0, 256, (h * w, 3)).astype(np.uint8)
    pts = np.zeros(h * w, dt)
    pts["x"], pts["y"], pts["z"] = xyz.T
    pts["rgb"] = (rgb[:, 0].astype(np.uint32) << 16) | (rgb[:, 1].astype(np.uint32) << 8) | rgb[:, 2]
    msg = M.point_cloud2_from_array(stamp, "camera_depth_optical_frame", pts, height=h, is_bigendian=big_endian, row_padding=8)
    ok = np.isfinite(xyz).all(1)
    return msg, {"xyz": xyz[ok].astype(np.float32), "rgb": rgb[ok]}


def camera_tf(stamp: float = T0) -> list[Transform]:
    """base_link ← camera_link ← camera_color_optical_frame (a RealSense mounted 0.3 m ahead, 0.5 m up)."""
    return [
        Transform("base_link", "camera_link", (0.3, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0), stamp, static=True),
        Transform("camera_link", "camera_color_optical_frame", (0.0, 0.015, 0.0), (-0.5, 0.5, -0.5, 0.5), stamp, static=True),
    ]


def rover_messages(n: int = 5, t0: float = T0, dt: float = 0.1) -> list[Message]:
    """A small rover log: cloud, rgb + depth + camera_info, gps (one frame without fix), odom,
    cmd_vel, tf_static, a start trigger — ``n`` frames ``dt`` apart, in log-time order."""
    out: list[Message] = [("/tf_static", M.TF_MESSAGE, M.tf_message(camera_tf(t0)), t0)]
    rng = np.random.default_rng(7)
    for i in range(n):
        t = t0 + i * dt
        xyz = rng.uniform(0.5, 4.0, (40, 3)).astype(np.float32)
        out += [
            ("/camera/depth/color/points", M.POINTCLOUD2, M.point_cloud2(t, "camera_color_optical_frame", xyz), t + 0.001),
            ("/camera/color/image_raw", M.IMAGE, M.image(t, "camera_color_optical_frame",
                                                         rng.integers(0, 256, (6, 8, 3), dtype=np.uint8), "rgb8"), t + 0.002),
            ("/camera/aligned_depth_to_color/image_raw", M.IMAGE, M.image(t, "camera_color_optical_frame",
                                                                          rng.integers(300, 4000, (6, 8)).astype(np.uint16), "16UC1"), t + 0.003),
            ("/camera/color/camera_info", M.CAMERA_INFO, M.camera_info(t, "camera_color_optical_frame", INTRINSICS), t + 0.004),
            ("/gps/fix", M.NAV_SAT_FIX, M.nav_sat_fix(t, "gps", 53.268 + 1e-6 * i, -0.524, 10.0, -1 if i == 0 else 2, [0.01, 0.01, 0.04]), t + 0.005),
            ("/odom", M.ODOMETRY, M.odometry(t, "odom", "base_link", Pose2D(0.04 * i, 0.0, 0.01 * i), 0.4, 0.1), t + 0.006),
            ("/cmd_vel", M.TWIST, M.twist(0.4, 0.1), t + 0.007),
        ]
    out.append(("/mission/start", M.EMPTY, M.empty(), t0 + 0.05))
    return sorted(out, key=lambda m: m[3])

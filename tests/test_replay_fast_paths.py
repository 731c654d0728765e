"""The replay's fast path changes nothing: the zero-copy x, y, z cloud (NaN / inf kept) gives the
row detector's and the replay's results of the fully decoded finite cloud."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from rowbag.config import Config, RowsConfig
from rowbag.io import decode as D
from rowbag.io import messages as M
from rowbag.perceive.rows import RowDetector
from rowbag.types import Pose2D, Transform
from tests.bags import realsense_cloud, velodyne_cloud

T0 = 1.7e9


@pytest.mark.parametrize("big_endian,float64", [(False, False), (True, False), (False, True)])
def test_xyz_cloud_keeps_every_point_and_its_finite_rows_are_the_decoded_cloud(big_endian, float64):
    msg, ref = realsense_cloud(1.0, h=12, w=16, big_endian=big_endian, float64=float64)
    raw = D.pointcloud2_to_xyz_cloud(msg)
    assert raw.xyz.shape == (12 * 16, 3) and raw.xyz.dtype == np.float32 and not raw.xyz.flags.writeable
    assert raw.rgb is None and raw.intensity is None and raw.stamp == 1.0
    assert not np.isfinite(raw.xyz).all()  # the NaN / inf points are still there
    np.testing.assert_array_equal(raw.xyz[np.isfinite(raw.xyz).all(axis=1)], ref["xyz"])


def test_xyz_cloud_is_a_view_of_the_message_buffer():
    msg, _ = velodyne_cloud(0.0, n=40)  # point_step 22, mixed types: a strided view (one row)
    raw = D.pointcloud2_to_xyz_cloud(msg)
    assert np.shares_memory(raw.xyz, D._bytes(msg.data))


def _scene_points(seed: int = 0) -> np.ndarray:
    """Two vine rows 2.5 m apart with an obstacle box, in a LIDAR frame 0.5 m above base_link."""
    rng = np.random.default_rng(seed)
    n = 6000
    x = rng.uniform(0.3, 6.0, n)
    y = np.where(rng.random(n) < 0.5, 1.25, -1.25) + rng.normal(0.0, 0.06, n)
    z = rng.uniform(-0.2, 1.0, n)
    box = np.column_stack([rng.uniform(2.5, 2.8, 200), rng.uniform(-0.1, 0.2, 200), rng.uniform(-0.3, 0.2, 200)])
    ground = np.column_stack([rng.uniform(0.3, 6, 2000), rng.uniform(-3, 3, 2000), np.full(2000, -0.5)])
    return np.vstack([np.column_stack([x, y, z]), box, ground]).astype(np.float32)


def test_row_detection_ignores_nan_and_inf_points_exactly():
    pts = _scene_points()
    t = np.eye(4)
    t[2, 3] = 0.5
    dirty = pts.copy()
    dirty[::7, 0] = np.nan  # partly non-finite points too
    dirty[3::11] = np.nan
    dirty[5::13, 1] = np.inf
    dirty[6::17, 2] = -np.inf
    finite = dirty[np.isfinite(dirty).all(axis=1)]
    a, b = RowDetector(RowsConfig()), RowDetector(RowsConfig())
    for k in range(3):  # frame-to-frame state evolves identically
        ra, rb = a.detect(dirty, t, float(k)), b.detect(finite, t, float(k))
        assert ra.status == rb.status and ra.status.usable
        assert (ra.left, ra.right, ra.lane_left, ra.lane_right, ra.width, ra.n_points) == \
               (rb.left, rb.right, rb.lane_left, rb.lane_right, rb.width, rb.n_points)
        np.testing.assert_array_equal(ra.obstacles, rb.obstacles)
    assert ra.obstacles.shape[0] > 0  # the box is seen
    only_nan = np.full((500, 3), np.nan, np.float32)
    assert a.detect(only_nan, t, 9.0).status == b.detect(np.zeros((0, 3), np.float32), t, 9.0).status


def _organized_bag(path: Path, frames: int = 12) -> Path:
    """Organized 40 x 60 clouds with 30 % NaN / inf pixels, odometry, cmd_vel and TF."""
    from rowbag.io.mcap_writer import McapWriter

    rng = np.random.default_rng(2)
    with McapWriter(path) as w:
        w.write("/tf_static", M.TF_MESSAGE, M.tf_message([Transform("base_link", "lidar", (0.0, 0.0, 0.5), (0, 0, 0, 1), T0, True)]), T0)
        for i in range(frames):
            t = T0 + i * 0.1
            pts = _scene_points(seed=i)[:2400]
            pts[rng.random(2400) < 0.3] = np.nan
            pts[rng.random(2400) < 0.01] = np.inf
            w.write("/points", M.POINTCLOUD2, M.point_cloud2(t, "lidar", pts, organized=(40, 60)), t)
            w.write("/odom", M.ODOMETRY, M.odometry(t, "odom", "base_link", Pose2D(0.04 * i, 0.0, 0.0), 0.4, 0.0), t + 0.001)
            w.write("/cmd_vel", M.TWIST, M.twist(0.4, 0.0), t + 0.002)
    return path


def _replay(bag_path: Path, finite: bool) -> list[dict]:
    from rowbag.io.reader import open_bag
    from rowbag.outputs.frames_csv import frame_record
    from rowbag.replay import Replayer

    with open_bag(bag_path) as bag:
        rep = Replayer(bag, Config(), finite_clouds=finite)
        out = []
        for fr in rep.frames():
            if not finite:
                assert fr.cloud.rgb is None and not np.isfinite(fr.cloud.xyz).all()
            rec = frame_record(fr.result, bag.start_time, fr.rec_cmd, fr.odom_twist)
            out.append({k: v for k, v in vars(rec).items() if not k.endswith("_ms")})
        return out


def test_replay_of_organized_clouds_with_nan_is_the_same_on_every_path(tmp_path):
    bag = _organized_bag(tmp_path / "organized.mcap")
    ref = _replay(bag, finite=True)
    assert len(ref) == 12 and all(r["row_status"] in ("ok", "one_side") for r in ref)
    assert _replay(bag, finite=False) == ref


def test_replay_bag_outputs_identical_to_its_finite_decoding(tmp_path, monkeypatch):
    from rowbag import replay as R

    bag = _organized_bag(tmp_path / "organized.mcap", frames=6)
    R.replay_bag(bag, tmp_path / "fast", Config(), progress=False, timings=False)
    monkeypatch.setattr(D, "pointcloud2_to_xyz_cloud", D.pointcloud2_to_cloud)  # the full decoder everywhere
    R.replay_bag(bag, tmp_path / "full", Config(), progress=False, timings=False)
    for name in ("frames.csv", "events.jsonl", "replay.mcap"):
        assert (tmp_path / "fast" / name).read_bytes() == (tmp_path / "full" / name).read_bytes(), name
    rows = list(csv.DictReader((tmp_path / "fast" / "frames.csv").open()))
    assert len(rows) == 6 and {r["row_status"] for r in rows} <= {"ok", "one_side"}

"""``rowbag simulate`` end to end: MCAP readable by mcap and rosbags, truth schema, determinism, CLI."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from tests.conftest import validate_against

from rowbag.config import Config, SimConfig
from rowbag.sim.simulate import SimOptions, simulate

CFG = Config(sim=SimConfig(row_length=8.0, rows=3))


@pytest.fixture(scope="module")
def camera_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "cam.mcap"
    opts = SimOptions(world="straight", sensor="d435", duration=2.0, sensor_rate=5.0, decimation=8, targets=1, seed=1)
    return simulate(opts, CFG, out)


def test_mcap_reads_with_mcap_ros2_decoder(camera_run):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    seen = {}
    with open(camera_run.mcap, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert all(c.compression == "zstd" for c in summary.chunk_indexes)
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            seen.setdefault(channel.topic, (schema.name, decoded))
    assert {t: s for t, (s, _) in seen.items()} == {
        "/tf_static": "tf2_msgs/msg/TFMessage", "/tf": "tf2_msgs/msg/TFMessage",
        "/odometry/filtered": "nav_msgs/msg/Odometry", "/gps/fix": "sensor_msgs/msg/NavSatFix",
        "/camera/color/image_raw": "sensor_msgs/msg/Image", "/camera/aligned_depth_to_color/image_raw": "sensor_msgs/msg/Image",
        "/camera/color/camera_info": "sensor_msgs/msg/CameraInfo", "/camera/aligned_depth_to_color/camera_info": "sensor_msgs/msg/CameraInfo",
        "/camera/depth/color/points": "sensor_msgs/msg/PointCloud2", "/cmd_vel": "geometry_msgs/msg/TwistStamped",
    }
    depth = seen["/camera/aligned_depth_to_color/image_raw"][1]
    assert depth.encoding == "16UC1" and (depth.width, depth.height) == (80, 45)
    static = seen["/tf_static"][1]
    assert {t.child_frame_id for t in static.transforms} == {"camera_link", "camera_color_optical_frame", "gps"}
    assert seen["/camera/depth/color/points"][1].header.frame_id == "camera_color_optical_frame"
    assert seen["/camera/depth/color/points"][1].header.stamp.sec == 1700000000


def test_mcap_reads_with_rosbags_and_rowbag_decode(camera_run):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from rowbag.io.decode import image_to_depth, navsatfix_to_fix, pointcloud2_to_cloud

    counts = {}
    with AnyReader([camera_run.mcap], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/camera/depth/color/points":
                cloud = pointcloud2_to_cloud(msg)
                assert cloud.xyz.shape[0] > 100 and cloud.rgb is not None
            elif conn.topic == "/camera/aligned_depth_to_color/image_raw":
                d = image_to_depth(msg).depth_m
                assert np.nanmin(d) > 0.2
            elif conn.topic == "/gps/fix":
                assert navsatfix_to_fix(msg).status == 2
    assert counts == camera_run.messages
    assert counts["/camera/color/image_raw"] == 11 and counts["/gps/fix"] == 11  # 5 Hz over [0, 2] s


def test_truth_sidecar_validates_and_tracks_the_lane(camera_run):
    truth = json.loads(camera_run.truth.read_text())
    validate_against(truth, "truth.schema.json")
    poses = truth["poses"]
    assert len(poses["t"]) == 21 and poses["t"][0] == 1700000000.0
    assert poses["x"][-1] > poses["x"][0] + 0.3  # the scripted driver moves along the lane
    lane = next(ln for ln in truth["lanes"] if ln["name"] == truth["drive_lane"])
    assert max(abs(y - lane["world"][0][1]) for y in poses["y"]) < 0.3
    assert truth["targets"][0]["kind"] == "fruit_box" and truth["geo_origin"]["utm_zone"] == "32N"
    e0 = truth["geo_origin"]["easting"]
    assert abs(poses["easting"][5] - e0 - poses["x"][5]) < 1e-3
    assert truth["collisions"] == []


def test_regeneration_is_byte_identical(tmp_path):
    opts = SimOptions(world="pergola", sensor="vlp16", duration=1.0, seed=5, targets=1, obstacles=1)
    cfg = Config(sim=dataclasses.replace(CFG.sim, lidar_azimuth_res=2.0))
    a = simulate(opts, cfg, tmp_path / "a.mcap")
    b = simulate(opts, cfg, tmp_path / "b.mcap")
    assert a.mcap.read_bytes() == b.mcap.read_bytes()
    assert a.truth.read_text() == b.truth.read_text()
    c = simulate(SimOptions(world="pergola", sensor="vlp16", duration=1.0, seed=6), cfg, tmp_path / "c.mcap")
    assert c.mcap.read_bytes() != a.mcap.read_bytes()


def test_collision_with_an_obstacle_is_recorded(tmp_path):
    cfg = Config(sim=dataclasses.replace(CFG.sim, speed=1.0, offset_amplitude=0.0, lidar_azimuth_res=4.0, row_length=6.0))
    opts = SimOptions(world="straight", sensor="vlp16", duration=6.0, obstacles=1, targets=0, seed=2, sensor_rate=2.0)
    result = simulate(opts, cfg, tmp_path / "hit.mcap")
    truth = json.loads(result.truth.read_text())
    assert result.collisions >= 1 and truth["collisions"][0]["kind"] == "obstacle"
    assert any(truth["poses"]["colliding"])


def test_cli_simulate_and_errors(tmp_path):
    out = tmp_path / "cli.mcap"
    cmd = [sys.executable, "-m", "rowbag", "simulate", "--world", "curved", "--sensor", "d455", "--duration", "0.5",
           "--image-mode", "cloud", "--decimation", "8", "--rate", "4", "-q", "-o", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert out.is_file() and out.with_suffix(".truth.json").is_file()
    bad = subprocess.run([sys.executable, "-m", "rowbag", "simulate", "--world", "riseholme", "-o", str(tmp_path / "x.mcap")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "--vines" in bad.stderr
    bad = subprocess.run([sys.executable, "-m", "rowbag", "simulate", "--sensor", "kinect", "-o", str(tmp_path / "x.mcap")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--sensor" in bad.stderr


def test_bad_sim_config_is_a_config_error(tmp_path):
    from rowbag.errors import ConfigError

    with pytest.raises(ConfigError, match="sim.gps_rate"):
        simulate(SimOptions(duration=1.0), Config(sim=SimConfig(gps_rate=0.0)), tmp_path / "x.mcap")
    with pytest.raises(ConfigError, match="sim.rows"):
        simulate(SimOptions(duration=1.0), Config(sim=SimConfig(rows=1)), tmp_path / "x.mcap")

"""McapWriter + messages: MCAP that mcap-ros2-support, mcap-ros1-support and rosbags decode."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader

from rowbag.io import messages as M
from rowbag.io.mcap_writer import McapWriter
from rowbag.io.typestore import ros2_store
from rowbag.types import CameraIntrinsics, Pose2D, Transform


def all_messages() -> list[tuple[str, str, object]]:
    xyz = np.arange(30, dtype=np.float32).reshape(10, 3)
    return [
        ("/points", M.POINTCLOUD2, M.point_cloud2(1.0, "lidar", xyz, rgb=np.full((10, 3), 200), intensity=np.arange(10), ring=np.arange(10))),
        ("/organized", M.POINTCLOUD2, M.point_cloud2(1.0, "cam", xyz, organized=(2, 5))),
        ("/img", M.IMAGE, M.image(1.0, "cam", np.arange(60, dtype=np.uint8).reshape(4, 5, 3), "rgb8")),
        ("/depth", M.IMAGE, M.image(1.0, "cam", np.full((4, 5), 1500, np.uint16), "16UC1")),
        ("/cimg", M.COMPRESSED_IMAGE, M.compressed_image(1.0, "cam", np.zeros((4, 5, 3), np.uint8), "png")),
        ("/cdepth", M.COMPRESSED_IMAGE, M.compressed_depth_image(1.0, "cam", np.ones((4, 5)), "16UC1")),
        ("/info", M.CAMERA_INFO, M.camera_info(1.0, "cam", CameraIntrinsics(5, 4, 3.0, 3.0, 2.5, 2.0))),
        ("/fix", M.NAV_SAT_FIX, M.nav_sat_fix(1.0, "gps", 53.2, -0.5, 10.0, 2, [1, 1, 2])),
        ("/odom", M.ODOMETRY, M.odometry(1.0, "odom", "base_link", Pose2D(1, 2, 0.5), 0.3, 0.1)),
        ("/cmd_vel", M.TWIST, M.twist(0.3, 0.1)),
        ("/cmd_stamped", M.TWIST_STAMPED, M.twist_stamped(1.0, "base_link", 0.3, 0.1)),
        ("/tf", M.TF_MESSAGE, M.tf_message([Transform("base_link", "cam", (1, 2, 3), (0, 0, 0, 1), 1.0)])),
        ("/markers", M.MARKER_ARRAY, M.marker_array([M.marker(1.0, "map", "rows", 1, M.MARKER_TYPES["line_strip"], points=np.zeros((3, 2)))])),
        ("/path", M.PATH, M.path(1.0, "map", np.array([[0, 0, 0], [1, 0, 0.1]]))),
        ("/start", M.EMPTY, M.empty()),
        ("/flag", M.BOOL, M.bool_msg(True)),
    ]


def write(path, encoding="ros2"):
    with McapWriter(path, encoding=encoding) as w:
        for i, (topic, msgtype, msg) in enumerate(all_messages()):
            w.write(topic, msgtype, msg, 100.0 + 0.1 * i)
    return path


def test_mcap_ros2_support_decodes_every_builder(tmp_path):
    from mcap_ros2.decoder import DecoderFactory

    path = write(tmp_path / "a.mcap")
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        got = {c.topic: (s, d) for s, c, _m, d in reader.iter_decoded_messages()}
    assert set(got) == {t for t, _, _ in all_messages()}
    for topic, msgtype, _ in all_messages():
        schema, _ = got[topic]
        assert schema.encoding == "ros2msg" and schema.name == msgtype
    assert got["/fix"][1].latitude == 53.2 and got["/fix"][1].status.status == 2
    assert got["/odom"][1].twist.twist.angular.z == pytest.approx(0.1)
    assert got["/points"][1].point_step == 24 and [f.name for f in got["/points"][1].fields] == ["x", "y", "z", "rgb", "intensity", "ring"]
    assert got["/tf"][1].transforms[0].child_frame_id == "cam"


def test_rosbags_decodes_with_the_embedded_schemas(tmp_path):
    path = write(tmp_path / "a.mcap")
    built = {t: m for t, _, m in all_messages()}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            store = _store_from(schema)
            msg = store.deserialize_cdr(message.data, schema.name)
            ref = built[channel.topic]
            assert bytes(store.serialize_cdr(msg, schema.name)) == bytes(ros2_store().serialize_cdr(ref, schema.name))


def _store_from(schema):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    text = schema.data.decode()
    store.register(get_types_from_msg(text, schema.name) if text else {schema.name: ([], [("structure_needs_at_least_one_member", (1, ("uint8", 0)))])})
    return store


def test_ros1_mcap_decodes_with_mcap_ros1_support(tmp_path):
    from mcap_ros1.decoder import DecoderFactory

    path = write(tmp_path / "r1.mcap", encoding="ros1")
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        got = {c.topic: (s, c, d) for s, c, _m, d in reader.iter_decoded_messages()}
    schema, channel, info = got["/info"]
    assert schema.encoding == "ros1msg" and schema.name == "sensor_msgs/CameraInfo" and channel.message_encoding == "ros1"
    assert list(info.K) == [3.0, 0, 2.5, 0, 3.0, 2.0, 0, 0, 1]
    assert got["/points"][2].header.seq == 0 and got["/points"][2].header.frame_id == "lidar"


def test_same_input_gives_identical_bytes(tmp_path):
    a = write(tmp_path / "a.mcap").read_bytes()
    b = write(tmp_path / "b.mcap").read_bytes()
    assert a == b


def test_bad_arguments_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="compression"):
        McapWriter(tmp_path / "x.mcap", compression="gzip")
    with pytest.raises(ValueError, match="organized"):
        M.point_cloud2(0.0, "f", np.zeros((5, 3)), organized=(2, 2))
    with pytest.raises(ValueError, match="encoding"):
        M.image(0.0, "f", np.zeros((2, 2)), "yuv422")


def test_time_splits_seconds_and_nanoseconds():
    t = M.time(1700000000.25)
    assert (t.sec, t.nanosec) == (1700000000, 250_000_000)
    t = M.time(2.9999999999)  # rounds up into the next second, never nanosec == 1e9
    assert (t.sec, t.nanosec) == (3, 0)

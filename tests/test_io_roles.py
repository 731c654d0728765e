"""Topic roles from message types, overrides, ambiguity, require()."""

from __future__ import annotations

import pytest

from rowbag.config import TopicsConfig
from rowbag.errors import InputError
from rowbag.io.reader import TopicInfo
from rowbag.io.roles import detect_roles, require


def topics(*items: tuple[str, str, int] | tuple[str, str, int, bool]) -> dict[str, TopicInfo]:
    out = {}
    for it in items:
        name, msgtype, count = it[:3]
        out[name] = TopicInfo(name, msgtype, count, 0.0, it[3] if len(it) > 3 else True)
    return out


REALSENSE = topics(
    ("/camera/color/image_raw", "sensor_msgs/msg/Image", 300),
    ("/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", 300),
    ("/camera/depth/image_rect_raw", "sensor_msgs/msg/Image", 300),
    ("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", 300),
    ("/camera/aligned_depth_to_color/camera_info", "sensor_msgs/msg/CameraInfo", 300),
    ("/camera/depth/color/points", "sensor_msgs/msg/PointCloud2", 300),
    ("/gps/fix", "sensor_msgs/msg/NavSatFix", 100),
    ("/odometry/filtered", "nav_msgs/msg/Odometry", 500),
    ("/cmd_vel", "geometry_msgs/msg/Twist", 200),
    ("/tf", "tf2_msgs/msg/TFMessage", 900),
    ("/tf_static", "tf2_msgs/msg/TFMessage", 1),
    ("/mission/start", "std_msgs/msg/Empty", 1),
    ("/mission/cancel", "std_msgs/msg/Bool", 1),
    ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", 50),
)


def test_realsense_rover_roles():
    r = detect_roles(REALSENSE, TopicsConfig())
    assert r.as_dict() == {
        "cloud": "/camera/depth/color/points", "rgb": "/camera/color/image_raw",
        "depth": "/camera/aligned_depth_to_color/image_raw", "camera_info": "/camera/aligned_depth_to_color/camera_info",
        "gps": "/gps/fix", "odom": "/odometry/filtered", "cmd_vel": "/cmd_vel", "tf": "/tf", "tf_static": "/tf_static",
        "start": "/mission/start", "cancel": "/mission/cancel",
    }
    assert any(n.startswith("depth: 2 candidates") and "name contains 'aligned'" in n for n in r.notes)
    assert r.role_of("/diagnostics") is None and r.role_of("/gps/fix") == "gps"


def test_two_clouds_most_messages_then_name():
    t = topics(("/b_points", "sensor_msgs/msg/PointCloud2", 10), ("/a_points", "sensor_msgs/msg/PointCloud2", 10),
               ("/velodyne_points", "sensor_msgs/msg/PointCloud2", 99))
    r = detect_roles(t)
    assert r.cloud == "/velodyne_points" and "most messages" in r.notes[0]
    del t["/velodyne_points"]
    r = detect_roles(t)
    assert r.cloud == "/a_points" and "alphabetically first" in r.notes[0]


def test_overrides_win_and_are_validated():
    r = detect_roles(REALSENSE, TopicsConfig(depth="/camera/depth/image_rect_raw", odom="/odometry/filtered"))
    assert r.depth == "/camera/depth/image_rect_raw"
    assert r.camera_info == "/camera/aligned_depth_to_color/camera_info"  # prefix tie → alphabetical
    with_depth_info = dict(REALSENSE, **topics(("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", 300)))
    r = detect_roles(with_depth_info, TopicsConfig(depth="/camera/depth/image_rect_raw"))
    assert r.camera_info == "/camera/depth/camera_info"
    with pytest.raises(InputError, match="--cloud-topic /nope: bag has no such topic; it has: /camera/"):
        detect_roles(REALSENSE, TopicsConfig(cloud="/nope"))
    with pytest.raises(InputError, match="--gps-topic /cmd_vel is geometry_msgs/msg/Twist; the gps role needs sensor_msgs/msg/NavSatFix"):
        detect_roles(REALSENSE, TopicsConfig(gps="/cmd_vel"))


def test_overridden_topic_is_not_reused_for_another_role():
    t = topics(("/left/image", "sensor_msgs/msg/Image", 5), ("/right/image", "sensor_msgs/msg/Image", 9))
    r = detect_roles(t, TopicsConfig(depth="/right/image"))
    assert (r.depth, r.rgb) == ("/right/image", "/left/image")


def test_unknown_types_get_no_role():
    t = topics(("/points", "sensor_msgs/msg/PointCloud2", 5, False))
    assert detect_roles(t).cloud is None


def test_require_lists_the_bag_topics():
    t = topics(("/odom", "nav_msgs/msg/Odometry", 3), ("/fix", "sensor_msgs/msg/NavSatFix", 2))
    r = detect_roles(t)
    assert require(r, "odom", t) == "/odom"
    with pytest.raises(InputError, match=r"^bag has no cloud topic; it has: /fix \(sensor_msgs/msg/NavSatFix\), /odom \(nav_msgs/msg/Odometry\)$"):
        require(r, "cloud", t)

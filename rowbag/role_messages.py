"""Role-topic messages as rowbag values: the decoding step shared by the serial replay
(rowbag.replay) and the prefetch workers (rowbag.replay_prefetch), so neither imports the other."""

from __future__ import annotations

from typing import Any

import numpy as np

from rowbag.types import Cloud


def decode_role_message(roles: Any, topic: str, msgtype: str, msg: Any, log_time: float,
                        finite_clouds: bool = False) -> Any:
    """The rowbag value of one message of a role topic (ValueError when malformed).
    ``finite_clouds``: full PointCloud2 decoding instead of the zero-copy x, y, z view."""
    from rowbag.io import decode

    compressed = "Compressed" in msgtype
    if topic == roles.odom:
        return decode.odometry_to_odom(msg)
    if topic == roles.cmd_vel:
        return decode.twist_to_twist(msg, log_time)
    if topic == roles.tf:
        return decode.tf_to_transforms(msg, static=False)
    if topic == roles.camera_info:
        return decode.camera_info_to_intrinsics(msg)
    if topic == roles.rgb:
        return (decode.compressed_to_color if compressed else decode.image_to_color)(msg)
    if topic == roles.depth:
        return (decode.compressed_to_depth if compressed else decode.image_to_depth)(msg)
    if topic == roles.cloud:
        return decode.pointcloud2_to_cloud(msg) if finite_clouds else decode.pointcloud2_to_xyz_cloud(msg)
    return None  # start / cancel triggers carry no value


def malformed_warning(topic: str, exc: ValueError) -> tuple[str, str]:
    """(key, message) of the counted warning for a message ``decode_role_message`` rejected."""
    return f"replay:{topic}", f"{topic}: {exc}; message skipped"


def scaled(cloud: Cloud, scale: float) -> Cloud:
    """The cloud in metres (thesis 5.2.1 step 1: ``frames.cloud_scale``)."""
    if scale == 1.0:
        return cloud
    return Cloud(cloud.stamp, cloud.frame_id, cloud.xyz * np.float32(scale), cloud.rgb, cloud.intensity)

"""Builders of ROS 2 message objects (rosbags ``ros2_humble`` classes) from plain values.

Used to write bags (simulator, replay outputs, tests). Stamps are float seconds; arrays are
numpy. The upper-case constants (``POINTCLOUD2``, ``ODOMETRY``, ...) are the ROS 2 type names
to pass to ``McapWriter.write`` with each builder's message.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from rowbag.geometry import rpy_quaternion, yaw_quaternion
from rowbag.io.decode import POINTFIELD_DTYPES
from rowbag.io.typestore import ros2_store
from rowbag.types import CameraIntrinsics, Pose2D, Transform

_T = ros2_store().types

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
NAV_SAT_FIX = "sensor_msgs/msg/NavSatFix"
ODOMETRY = "nav_msgs/msg/Odometry"
PATH = "nav_msgs/msg/Path"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
MARKER = "visualization_msgs/msg/Marker"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
EMPTY = "std_msgs/msg/Empty"
BOOL = "std_msgs/msg/Bool"

_DTYPE_TO_POINTFIELD = {np.dtype(v).str[1:]: k for k, v in POINTFIELD_DTYPES.items()}


# ------------------------------------------------------------------------------------- basics


def to_nanoseconds(t: float) -> int:
    """Float seconds → integer nanoseconds, exact for the fraction (1700000000.25 → ...250000000)."""
    sec = math.floor(t)
    return sec * 1_000_000_000 + int(round((t - sec) * 1e9))


def time(stamp: float) -> Any:
    """builtin_interfaces/Time from float seconds (rounded to the nanosecond)."""
    sec, nsec = divmod(to_nanoseconds(stamp), 1_000_000_000)
    return _T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def header(stamp: float, frame_id: str) -> Any:
    return _T["std_msgs/msg/Header"](stamp=time(stamp), frame_id=frame_id)


def _vector3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return _T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _point(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return _T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z))


def _quaternion(x: float = 0.0, y: float = 0.0, z: float = 0.0, w: float = 1.0) -> Any:
    return _T["geometry_msgs/msg/Quaternion"](x=float(x), y=float(y), z=float(z), w=float(w))


def attitude_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of roll-pitch-yaw; exactly ``yaw_quaternion`` when roll = pitch = 0."""
    return yaw_quaternion(yaw) if roll == 0.0 and pitch == 0.0 else rpy_quaternion(roll, pitch, yaw)


def _pose(x: float, y: float, yaw: float, z: float = 0.0, roll: float = 0.0, pitch: float = 0.0) -> Any:
    return _T["geometry_msgs/msg/Pose"](position=_point(x, y, z),
                                        orientation=_quaternion(*attitude_quaternion(roll, pitch, yaw)))


def _u8(data: bytes | np.ndarray) -> np.ndarray:
    """The bytes of ``data`` as a flat uint8 array (the type of ROS ``uint8[]`` fields)."""
    if isinstance(data, np.ndarray):
        return np.ascontiguousarray(data).view(np.uint8).reshape(-1)
    return np.frombuffer(bytes(data), dtype=np.uint8)


# -------------------------------------------------------------------------------- point cloud


def point_field(name: str, offset: int, datatype: int, count: int = 1) -> Any:
    return _T["sensor_msgs/msg/PointField"](name=name, offset=offset, datatype=datatype, count=count)


def pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 RGB → (N,) float32 with the bytes of 0x00RRGGBB (PCL's packed ``rgb``)."""
    rgb = np.asarray(rgb, dtype=np.uint32)
    return ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).astype(np.uint32).view(np.float32)


def point_cloud2_from_array(stamp: float, frame_id: str, points: np.ndarray, height: int = 1, is_bigendian: bool = False, row_padding: int = 0) -> Any:
    """PointCloud2 from a structured array; its dtype (names, offsets, itemsize) is the layout.

    Any layout is possible this way (padding, odd offsets, float64, big-endian); ``row_padding``
    adds that many zero bytes at the end of each row (row_step > width * point_step).
    """
    points = np.ascontiguousarray(points.reshape(-1))
    dt = points.dtype
    fields = []
    for name in dt.names or ():
        fdt, off = dt.fields[name][:2]
        base = fdt.base if fdt.subdtype else fdt
        count = int(np.prod(fdt.shape)) if fdt.subdtype else 1
        fields.append(point_field(name, off, _DTYPE_TO_POINTFIELD[base.str[1:]], count))
    n = points.shape[0]
    width = n // height if n else 0
    row = points.view(np.uint8).reshape(height, width * dt.itemsize) if n else np.zeros((height, 0), np.uint8)
    if row_padding:
        row = np.concatenate([row, np.zeros((height, row_padding), np.uint8)], axis=1)
    is_dense = True
    for name in ("x", "y", "z"):
        if dt.names and name in dt.names and np.issubdtype(dt[name], np.floating):
            is_dense &= bool(np.isfinite(points[name]).all())
    return _T[POINTCLOUD2](
        header=header(stamp, frame_id), height=height, width=width, fields=fields,
        is_bigendian=is_bigendian, point_step=dt.itemsize, row_step=row.shape[1],
        data=np.ascontiguousarray(row).reshape(-1), is_dense=is_dense,
    )


def point_cloud2(
    stamp: float,
    frame_id: str,
    xyz: np.ndarray,
    rgb: np.ndarray | None = None,
    intensity: np.ndarray | None = None,
    ring: np.ndarray | None = None,
    organized: tuple[int, int] | None = None,
) -> Any:
    """PointCloud2 with float32 x, y, z [, packed float32 rgb] [, float32 intensity] [, uint16 ring].

    ``organized=(h, w)`` makes an organized cloud (``xyz`` has h*w rows, NaN for no return).
    """
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    names: list[tuple[str, str]] = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if rgb is not None:
        names.append(("rgb", "<f4"))
    if intensity is not None:
        names.append(("intensity", "<f4"))
    if ring is not None:
        names.append(("ring", "<u2"))
    itemsize = -(-sum(np.dtype(t).itemsize for _, t in names) // 4) * 4  # pad to 4 bytes
    dt = np.dtype({"names": [n for n, _ in names], "formats": [t for _, t in names],
                   "offsets": list(np.cumsum([0] + [np.dtype(t).itemsize for _, t in names[:-1]])), "itemsize": itemsize})
    arr = np.zeros(xyz.shape[0], dtype=dt)
    arr["x"], arr["y"], arr["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if rgb is not None:
        arr["rgb"] = pack_rgb(np.asarray(rgb).reshape(-1, 3))
    if intensity is not None:
        arr["intensity"] = np.asarray(intensity, np.float32).reshape(-1)
    if ring is not None:
        arr["ring"] = np.asarray(ring, np.uint16).reshape(-1)
    height = 1
    if organized is not None:
        h, w = organized
        if h * w != xyz.shape[0]:
            raise ValueError(f"organized={organized} needs {h * w} points, got {xyz.shape[0]}")
        height = h
    return point_cloud2_from_array(stamp, frame_id, arr, height=height)


# ------------------------------------------------------------------------------------- images

_IMAGE_CHANNELS = {"rgb8": (3, np.uint8), "bgr8": (3, np.uint8), "rgba8": (4, np.uint8), "bgra8": (4, np.uint8),
                   "mono8": (1, np.uint8), "16UC1": (1, np.uint16), "mono16": (1, np.uint16), "32FC1": (1, np.float32)}


def image(stamp: float, frame_id: str, array: np.ndarray, encoding: str) -> Any:
    """sensor_msgs/Image; ``array`` is (H, W[, C]) in the layout ``encoding`` names (little-endian)."""
    if encoding not in _IMAGE_CHANNELS:
        raise ValueError(f"unsupported encoding {encoding!r}; one of {sorted(_IMAGE_CHANNELS)}")
    channels, dtype = _IMAGE_CHANNELS[encoding]
    arr = np.ascontiguousarray(array, dtype=np.dtype(dtype).newbyteorder("<"))
    h, w = arr.shape[:2]
    return _T[IMAGE](header=header(stamp, frame_id), height=h, width=w, encoding=encoding, is_bigendian=0,
                     step=w * channels * arr.itemsize, data=_u8(arr))


def compressed_image(stamp: float, frame_id: str, rgb: np.ndarray, format: str = "jpeg", quality: int = 90) -> Any:
    """sensor_msgs/CompressedImage of an (H, W, 3) RGB uint8 image, ``format`` "jpeg" or "png"."""
    if format not in ("jpeg", "png"):
        raise ValueError(f"format must be 'jpeg' or 'png', not {format!r}")
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb, np.uint8), cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if format == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 3]
    ok, buf = cv2.imencode(".jpg" if format == "jpeg" else ".png", bgr, params)
    if not ok:
        raise ValueError("OpenCV could not encode the image")
    return _T[COMPRESSED_IMAGE](header=header(stamp, frame_id), format=f"rgb8; {format} compressed bgr8", data=_u8(buf))


def compressed_depth_image(stamp: float, frame_id: str, depth_m: np.ndarray, encoding: str = "16UC1",
                           depth_max: float = 10.0, depth_quantization: float = 100.0) -> Any:
    """ROS ``compressedDepth`` CompressedImage (12-byte ConfigHeader then PNG), as
    compressed_depth_image_transport writes it: 16UC1 as millimetres, 32FC1 as quantised inverse depth."""
    depth = np.asarray(depth_m, np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    if encoding == "16UC1":
        png_src = np.where(valid, np.round(depth * 1000.0), 0).clip(0, 65535).astype(np.uint16)
        qa = qb = 0.0
    elif encoding == "32FC1":
        qa = depth_quantization * (depth_quantization + 1.0)
        qb = 1.0 - qa / depth_max
        inv = np.zeros(depth.shape, np.float64)
        keep = valid & (depth < depth_max)
        inv[keep] = qa / depth[keep] + qb
        png_src = inv.clip(0, 65535).astype(np.uint16)
    else:
        raise ValueError(f"compressedDepth encoding must be 16UC1 or 32FC1, not {encoding!r}")
    ok, buf = cv2.imencode(".png", png_src)
    if not ok:
        raise ValueError("OpenCV could not encode the depth image")
    config = np.array([(0, qa, qb)], dtype=[("format", "<i4"), ("a", "<f4"), ("b", "<f4")]).tobytes()
    return _T[COMPRESSED_IMAGE](header=header(stamp, frame_id), format=f"{encoding}; compressedDepth png",
                                data=_u8(config + buf.tobytes()))


def camera_info(stamp: float, frame_id: str, intrinsics: CameraIntrinsics) -> Any:
    """sensor_msgs/CameraInfo of a pinhole camera without distortion."""
    i = intrinsics
    k = np.array([i.fx, 0, i.cx, 0, i.fy, i.cy, 0, 0, 1], np.float64)
    p = np.array([i.fx, 0, i.cx, 0, 0, i.fy, i.cy, 0, 0, 0, 1, 0], np.float64)
    roi = _T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return _T[CAMERA_INFO](header=header(stamp, frame_id), height=i.height, width=i.width, distortion_model="plumb_bob",
                           d=np.zeros(5), k=k, r=np.eye(3).reshape(-1), p=p, binning_x=0, binning_y=0, roi=roi)


# ------------------------------------------------------------------------------- navigation


def nav_sat_fix(stamp: float, frame_id: str, lat: float, lon: float, alt: float, status: int = 0,
                cov: Sequence[float] | None = None) -> Any:
    """sensor_msgs/NavSatFix; ``status`` -1 no fix, 0 fix, 1 SBAS, 2 GBAS (RTK); ``cov`` 9 values, 3 (diagonal) or none (unknown)."""
    cv = np.asarray(() if cov is None else cov, np.float64).reshape(-1)
    if cv.size == 0:
        c, ctype = np.zeros(9), 0  # COVARIANCE_TYPE_UNKNOWN
    elif cv.size == 3:
        c, ctype = np.diag(cv).reshape(-1), 2  # DIAGONAL_KNOWN
    elif cv.size == 9:
        c, ctype = cv, 3  # KNOWN
    else:
        raise ValueError(f"NavSatFix covariance needs 0, 3 or 9 values, got {cv.size}")
    st = _T["sensor_msgs/msg/NavSatStatus"](status=int(status), service=1)
    return _T[NAV_SAT_FIX](header=header(stamp, frame_id), status=st, latitude=float(lat), longitude=float(lon),
                           altitude=float(alt), position_covariance=c, position_covariance_type=ctype)


def twist(v: float, w: float) -> Any:
    """geometry_msgs/Twist: linear.x = v, angular.z = w."""
    return _T[TWIST](linear=_vector3(v), angular=_vector3(0.0, 0.0, w))


def twist_stamped(stamp: float, frame_id: str, v: float, w: float) -> Any:
    return _T[TWIST_STAMPED](header=header(stamp, frame_id), twist=twist(v, w))


def odometry(stamp: float, frame: str, child: str, pose: Pose2D, v: float, w: float,
             roll: float = 0.0, pitch: float = 0.0) -> Any:
    """nav_msgs/Odometry of a pose (x, y, yaw; roll / pitch in the orientation when given) with
    body-frame twist (v forward, w yaw rate)."""
    pwc = _T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(pose.x, pose.y, pose.yaw, roll=roll, pitch=pitch),
                                                     covariance=np.zeros(36))
    twc = _T["geometry_msgs/msg/TwistWithCovariance"](twist=twist(v, w), covariance=np.zeros(36))
    return _T[ODOMETRY](header=header(stamp, frame), child_frame_id=child, pose=pwc, twist=twc)


def tf_message(transforms: Sequence[Transform]) -> Any:
    """tf2_msgs/TFMessage; each Transform's stamp and parent/child frames are kept."""
    out = []
    for t in transforms:
        tr = _T["geometry_msgs/msg/Transform"](translation=_vector3(*t.translation), rotation=_quaternion(*t.rotation))
        out.append(_T["geometry_msgs/msg/TransformStamped"](header=header(t.stamp, t.parent), child_frame_id=t.child, transform=tr))
    return _T[TF_MESSAGE](transforms=out)


def path(stamp: float, frame_id: str, xy_yaw: np.ndarray) -> Any:
    """nav_msgs/Path from an (N, 3) array of x, y, yaw."""
    head = header(stamp, frame_id)  # one instance shared by the poses: serialisation only reads it
    poses = [_T["geometry_msgs/msg/PoseStamped"](header=head, pose=_pose(x, y, yaw))
             for x, y, yaw in np.asarray(xy_yaw, np.float64).reshape(-1, 3).tolist()]
    return _T[PATH](header=head, poses=poses)


# ------------------------------------------------------------------------------------ markers


def color(r: float, g: float, b: float, a: float = 1.0) -> Any:
    return _T["std_msgs/msg/ColorRGBA"](r=float(r), g=float(g), b=float(b), a=float(a))


def marker(
    stamp: float,
    frame_id: str,
    ns: str,
    id: int,  # noqa: A002 - the ROS field name
    type: int,  # noqa: A002
    points: np.ndarray | None = None,
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    scale: tuple[float, float, float] = (0.05, 0.05, 0.05),
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0),
    text: str = "",
    action: int = 0,
    lifetime: float = 0.0,
) -> Any:
    """visualization_msgs/Marker; ``type`` e.g. ``MARKER_TYPES["line_strip"]``; ``pose`` x, y, yaw;
    ``points`` (N, 2|3) for line/point/list markers."""
    pts = []
    if points is not None:
        p = np.asarray(points, np.float64)
        p = np.hstack([p, np.zeros((p.shape[0], 1))]) if p.shape[1] == 2 else p
        point = _T["geometry_msgs/msg/Point"]
        pts = [point(x=x, y=y, z=z) for x, y, z in p.tolist()]  # Python floats, one conversion
    lsec, lnsec = divmod(to_nanoseconds(lifetime), 1_000_000_000)
    return _T[MARKER](
        header=header(stamp, frame_id), ns=ns, id=int(id), type=int(type), action=int(action),
        pose=_pose(*pose), scale=_vector3(*scale), color=color(*rgba),
        lifetime=_T["builtin_interfaces/msg/Duration"](sec=lsec, nanosec=lnsec), frame_locked=False,
        points=pts, colors=[], texture_resource="", texture=_NO_TEXTURE, uv_coordinates=[], text=text,
        mesh_resource="", mesh_file=_NO_MESH, mesh_use_embedded_materials=False,
    )


# The unused texture / mesh fields of every marker: one shared instance each (serialisation
# only reads them).
_NO_TEXTURE = _T[COMPRESSED_IMAGE](header=header(0.0, ""), format="", data=np.zeros(0, np.uint8))
_NO_MESH = _T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8))


MARKER_TYPES = {"arrow": 0, "cube": 1, "sphere": 2, "cylinder": 3, "line_strip": 4, "line_list": 5, "cube_list": 6,
                "sphere_list": 7, "points": 8, "text": 9, "mesh": 10, "triangle_list": 11}
MARKER_DELETE = 2  # visualization_msgs/Marker action DELETE


def marker_array(markers: Sequence[Any]) -> Any:
    return _T[MARKER_ARRAY](markers=list(markers))


def empty() -> Any:
    """std_msgs/Empty (e.g. a mission start/cancel trigger)."""
    return _T[EMPTY](structure_needs_at_least_one_member=0)


def bool_msg(value: bool) -> Any:
    """std_msgs/Bool."""
    return _T[BOOL](data=bool(value))

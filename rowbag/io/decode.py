"""Pure converters from decoded ROS message objects to rowbag's typed values (vectorised numpy).

They accept ROS 1 and ROS 2 message objects alike (``K`` or ``k`` in CameraInfo). A malformed
message raises ``ValueError``; callers count and skip it.

PointCloud2 decoding views the message buffer in place with a structured dtype built from the
message's fields (offsets, ``point_step``, ``row_step`` padding, byte order), so the only copy is
the final gather of the finite points into a contiguous (N, 3) float32 array.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import cv2
import numpy as np

from rowbag.geometry import roll_pitch_from_quaternion, yaw_from_quaternion
from rowbag.types import CameraIntrinsics, Cloud, ColorImage, DepthImage, GpsFix, Odometry, Pose2D, Transform, Twist

# sensor_msgs/PointField datatypes
POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
T = TypeVar("T")
COLOR_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8UC1": 1, "8UC3": 3, "8UC4": 4}


def malformed_as_value_error(convert: Callable[..., T]) -> Callable[..., T]:
    """``convert`` raising ValueError for every malformed message: a message whose schema lacks
    a field or has one of another type (AttributeError, TypeError, ...) is malformed input too."""

    @functools.wraps(convert)
    def wrapper(*args: Any, **kwargs: Any) -> T:
        try:
            return convert(*args, **kwargs)
        except (AttributeError, TypeError, KeyError, IndexError, OverflowError) as exc:
            raise ValueError(f"message does not have the layout of its type ({type(exc).__name__}: {exc})") from exc

    return wrapper


def stamp_of(msg: Any, fallback: float | None = None) -> float:
    """Header stamp in float seconds; ``fallback`` (e.g. log time) for messages without a header."""
    header = getattr(msg, "header", None)
    if header is None:
        if fallback is None:
            raise ValueError(f"{type(msg).__name__} has no header stamp")
        return float(fallback)
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _bytes(data: Any) -> np.ndarray:
    """The uint8 buffer of a message's ``data`` field without copying when possible."""
    if isinstance(data, np.ndarray):
        return data.view(np.uint8).reshape(-1)
    return np.frombuffer(memoryview(data), dtype=np.uint8)


# --------------------------------------------------------------------------------- PointCloud2


def cloud_dtype(msg: Any, names: tuple[str, ...] | None = None) -> np.dtype:
    """Structured dtype of one point (itemsize = point_step), from the message's PointFields."""
    order = ">" if msg.is_bigendian else "<"
    fields = {}
    for f in msg.fields:
        if names is not None and f.name not in names:
            continue  # unused fields (padding "_" fields included) are never interpreted
        if f.datatype not in POINTFIELD_DTYPES:
            raise ValueError(f"PointField {f.name!r} has unknown datatype {f.datatype}")
        base = np.dtype(order + POINTFIELD_DTYPES[f.datatype])
        fields[f.name] = ((base, (f.count,)) if f.count > 1 else base, f.offset)
    end = max((off + np.dtype(dt).itemsize for dt, off in fields.values()), default=0)
    if end > msg.point_step:
        raise ValueError(f"PointCloud2 fields extend to byte {end} beyond point_step {msg.point_step}")
    return np.dtype({"names": list(fields), "formats": [v[0] for v in fields.values()],
                     "offsets": [v[1] for v in fields.values()], "itemsize": msg.point_step})


def _strided(msg: Any, dtype: np.dtype) -> np.ndarray:
    """(height, width) array of ``dtype`` (itemsize = point_step) over the buffer, no copy."""
    h, w, ps, rs = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    if h * w == 0:
        return np.zeros((h, w), dtype)
    if rs < w * ps:
        raise ValueError(f"PointCloud2 row_step {rs} < width {w} x point_step {ps}")
    buf = _bytes(msg.data)
    need = (h - 1) * rs + w * ps
    if buf.size < need:
        raise ValueError(f"PointCloud2 data has {buf.size} bytes, layout needs {need}")
    return np.ndarray((h, w), dtype=dtype, buffer=buf, strides=(rs, ps))


def cloud_points(msg: Any, names: tuple[str, ...] | None = None) -> np.ndarray:
    """(height, width) structured view of the cloud buffer (no copy; honours row_step padding)."""
    return _strided(msg, cloud_dtype(msg, names))


def xyz_view(msg: Any) -> np.ndarray:
    """(height, width, 3) x, y, z: a view of the buffer when x, y, z are consecutive floats of one
    type (the usual layout), else a stacked copy."""
    f = {fl.name: fl for fl in msg.fields}
    x, y, z = f["x"], f["y"], f["z"]
    order = ">" if msg.is_bigendian else "<"
    base = np.dtype(order + POINTFIELD_DTYPES.get(x.datatype, "u1"))  # unknown types fail in cloud_points
    if x.datatype == y.datatype == z.datatype and base.kind == "f" and y.offset == x.offset + base.itemsize \
            and z.offset == x.offset + 2 * base.itemsize and x.count == y.count == z.count == 1:
        dt = np.dtype({"names": ["xyz"], "formats": [(base, (3,))], "offsets": [x.offset], "itemsize": msg.point_step})
        return _strided(msg, dt)["xyz"]
    pts = cloud_points(msg, ("x", "y", "z"))
    return np.stack([pts["x"], pts["y"], pts["z"]], axis=-1)


def _unpack_rgb(packed: np.ndarray) -> np.ndarray:
    """Packed 0x00RRGGBB (float32 or uint32 bytes, either byte order) → (N, 3) uint8."""
    packed = np.ascontiguousarray(packed)
    if packed.dtype.kind == "f" and packed.dtype.itemsize == 4:
        packed = packed.view(np.dtype(np.uint32).newbyteorder(packed.dtype.byteorder))
    v = packed.astype(np.dtype("<u4"), copy=False)
    return np.ascontiguousarray(v.view(np.uint8).reshape(-1, 4)[:, 2::-1])  # little-endian bytes B, G, R, 0


def _field_names(msg: Any) -> set[str]:
    """The PointField names of a PointCloud2; ValueError unless x, y and z are among them."""
    names = {f.name for f in msg.fields}
    if not {"x", "y", "z"} <= names:
        raise ValueError(f"PointCloud2 has no x, y, z fields (fields: {sorted(names)})")
    return names


@malformed_as_value_error
def pointcloud2_to_cloud(msg: Any) -> Cloud:
    """sensor_msgs/PointCloud2 → Cloud: finite xyz (N, 3) float32, with rgb / intensity when present.

    When every point is finite and x, y, z are packed float32 without padding, ``xyz`` is a
    read-only zero-copy view of the message buffer; otherwise one gather copy.
    """
    names = _field_names(msg)
    xyz = xyz_view(msg)  # (h, w, 3)
    finite = np.isfinite(xyz[..., 0]) & np.isfinite(xyz[..., 1]) & np.isfinite(xyz[..., 2])
    if finite.all():
        keep: Any = (slice(None), slice(None))
        xyz_out = np.ascontiguousarray(xyz.reshape(-1, 3), dtype=np.float32)
    else:
        keep = finite
        xyz_out = np.ascontiguousarray(xyz[finite], dtype=np.float32)
    color = next((n for n in ("rgb", "rgba") if n in names), None)
    extra = tuple(n for n in ("intensity", "r", "g", "b", color) if n in names)
    rgb = intensity = None
    if extra:
        pts = cloud_points(msg, extra)
        if color is not None:
            rgb = _unpack_rgb(pts[color][keep].reshape(-1))
        elif {"r", "g", "b"} <= names:
            rgb = np.stack([pts[c][keep].reshape(-1) for c in "rgb"], axis=-1).astype(np.uint8)
        if "intensity" in names:
            intensity = pts["intensity"][keep].reshape(-1).astype(np.float32)
    return Cloud(stamp=stamp_of(msg), frame_id=msg.header.frame_id, xyz=xyz_out, rgb=rgb, intensity=intensity)


@malformed_as_value_error
def pointcloud2_to_xyz_cloud(msg: Any) -> Cloud:
    """sensor_msgs/PointCloud2 → Cloud of x, y, z only, **non-finite points kept**, no copy.

    ``xyz`` is an (H·W, 3) float32 view of the message buffer (a stacked copy for unusual
    layouts), read-only, NaN where an organized cloud has no return; no rgb / intensity. For
    consumers that drop non-finite points themselves — the row detector's crop does — this skips
    the finiteness pass and the gather copy of ``pointcloud2_to_cloud`` (several ms at 640x480).
    """
    _field_names(msg)  # ValueError without x, y, z
    xyz = xyz_view(msg).reshape(-1, 3)
    if xyz.dtype != np.float32:  # float64 fields: one converting copy
        xyz = xyz.astype(np.float32)
    xyz.flags.writeable = False
    return Cloud(stamp=stamp_of(msg), frame_id=msg.header.frame_id, xyz=xyz)


# -------------------------------------------------------------------------------------- images


def _image_array(msg: Any, dtype: str, channels: int) -> np.ndarray:
    """(H, W[, C]) view of an Image buffer honouring ``step`` and byte order."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    dt = np.dtype((">" if msg.is_bigendian else "<") + dtype)
    if step < w * channels * dt.itemsize:
        raise ValueError(f"Image step {step} too small for width {w} x {channels} x {dt.itemsize} bytes")
    buf = _bytes(msg.data)
    if h and buf.size < (h - 1) * step + w * channels * dt.itemsize:
        raise ValueError(f"Image data has {buf.size} bytes, {h}x{w} {msg.encoding} needs more")
    shape = (h, w, channels) if channels > 1 else (h, w)
    strides = (step, channels * dt.itemsize, dt.itemsize) if channels > 1 else (step, dt.itemsize)
    return np.ndarray(shape, dtype=dt, buffer=buf, strides=strides)


@malformed_as_value_error
def image_to_color(msg: Any) -> ColorImage:
    """sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8; 8UC3 as bgr8) → RGB uint8."""
    enc = msg.encoding
    channels = COLOR_CHANNELS.get(enc)
    if channels is None:
        raise ValueError(f"unsupported colour image encoding {enc!r}; expected one of {', '.join(COLOR_CHANNELS)}")
    a = _image_array(msg, "u1", channels)
    if enc == "rgb8":
        rgb = np.ascontiguousarray(a)
    elif enc == "rgba8":
        rgb = np.ascontiguousarray(a[..., :3])
    elif enc in ("bgr8", "8UC3", "bgra8", "8UC4"):
        rgb = np.ascontiguousarray(a[..., 2::-1])
    else:
        rgb = cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_GRAY2RGB)
    return ColorImage(stamp=stamp_of(msg), frame_id=msg.header.frame_id, rgb=rgb)


def _depth_metres(raw: np.ndarray, millimetres: bool) -> np.ndarray:
    d = raw.astype(np.float32)
    if millimetres:
        d *= np.float32(1e-3)
    d[~(np.isfinite(d) & (d > 0))] = np.nan  # 0 (no return), negative and inf are invalid
    return d


@malformed_as_value_error
def image_to_depth(msg: Any) -> DepthImage:
    """sensor_msgs/Image 16UC1 / mono16 (mm) or 32FC1 (m) → metres float32, NaN where invalid."""
    if msg.encoding in ("16UC1", "mono16"):
        depth = _depth_metres(_image_array(msg, "u2", 1), millimetres=True)
    elif msg.encoding == "32FC1":
        depth = _depth_metres(_image_array(msg, "f4", 1), millimetres=False)
    else:
        raise ValueError(f"unsupported depth image encoding {msg.encoding!r}; expected 16UC1 (mm) or 32FC1 (m)")
    return DepthImage(stamp=stamp_of(msg), frame_id=msg.header.frame_id, depth_m=depth)


@malformed_as_value_error
def is_compressed_depth(msg: Any) -> bool:
    """A CompressedImage whose format marks it as depth (compressedDepth, or 16UC1/32FC1 PNG)."""
    fmt = msg.format.lower()
    return "compresseddepth" in fmt or fmt.startswith(("16uc1", "32fc1", "mono16"))


@malformed_as_value_error
def compressed_to_color(msg: Any) -> ColorImage:
    """sensor_msgs/CompressedImage (jpeg / png) → RGB uint8 (OpenCV decodes)."""
    if is_compressed_depth(msg):
        raise ValueError(f"CompressedImage format {msg.format!r} is depth, not colour")
    img = cv2.imdecode(_bytes(msg.data), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"OpenCV could not decode CompressedImage ({msg.format!r})")
    return ColorImage(stamp=stamp_of(msg), frame_id=msg.header.frame_id, rgb=cv2.cvtColor(img, cv2.COLOR_BGR2RGB))


@malformed_as_value_error
def compressed_to_depth(msg: Any) -> DepthImage:
    """ROS compressedDepth (``"16UC1; compressedDepth png"``: 12-byte ConfigHeader then PNG) → metres.

    16UC1 holds millimetres; 32FC1 holds quantised inverse depth, depth = A / (v - B) with the
    header's depthQuantA/B (compressed_depth_image_transport). A plain 16-bit PNG is millimetres.
    """
    fmt = msg.format
    buf = _bytes(msg.data)
    if "rvl" in fmt.lower():
        raise ValueError(f"compressedDepth RVL ({fmt!r}) is not supported; record with the png codec")
    encoding = fmt.split(";")[0].strip()
    if "compresseddepth" in fmt.lower():
        if buf.size < 12:
            raise ValueError("compressedDepth message shorter than its 12-byte ConfigHeader")
        _fmt, qa, qb = np.frombuffer(buf[:12].tobytes(), dtype=[("f", "<i4"), ("a", "<f4"), ("b", "<f4")])[0]
        png = buf[12:]
    else:
        qa = qb = 0.0
        png = buf
    raw = cv2.imdecode(png, cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ValueError(f"OpenCV could not decode compressed depth ({fmt!r})")
    if encoding == "32FC1":
        inv = raw.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(inv > 0, np.float32(qa) / (inv - np.float32(qb)), np.nan).astype(np.float32)
        depth = _depth_metres(depth, millimetres=False)
    elif raw.dtype == np.uint16:
        depth = _depth_metres(raw, millimetres=True)
    else:
        raise ValueError(f"compressed depth {fmt!r} decoded to {raw.dtype}, expected 16-bit")
    return DepthImage(stamp=stamp_of(msg), frame_id=msg.header.frame_id, depth_m=depth)


@malformed_as_value_error
def camera_info_to_intrinsics(msg: Any) -> CameraIntrinsics:
    """sensor_msgs/CameraInfo → pinhole intrinsics from the K matrix."""
    k = np.asarray(msg.k if hasattr(msg, "k") else msg.K, dtype=np.float64).reshape(-1)  # ROS 2 k, ROS 1 K
    if k.size != 9 or k[0] <= 0 or k[4] <= 0:
        raise ValueError(f"CameraInfo K is not a valid camera matrix: {k.tolist()}")
    return CameraIntrinsics(width=int(msg.width), height=int(msg.height), fx=float(k[0]), fy=float(k[4]),
                            cx=float(k[2]), cy=float(k[5]), frame_id=msg.header.frame_id)


# ----------------------------------------------------------------------------------- navigation


@malformed_as_value_error
def navsatfix_to_fix(msg: Any) -> GpsFix:
    """sensor_msgs/NavSatFix → GpsFix (status -1 no fix .. 2 RTK; covariance empty when unknown)."""
    cov = tuple(float(c) for c in np.asarray(msg.position_covariance).reshape(-1)) if msg.position_covariance_type else ()
    return GpsFix(stamp=stamp_of(msg), latitude=float(msg.latitude), longitude=float(msg.longitude),
                  altitude=float(msg.altitude), status=int(msg.status.status), covariance=cov)


@malformed_as_value_error
def odometry_to_odom(msg: Any) -> Odometry:
    """nav_msgs/Odometry → planar pose (x, y, yaw), body twist (v = linear.x, w = angular.z) and
    the attitude (roll, pitch) of its orientation."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    t = msg.twist.twist
    roll, pitch = roll_pitch_from_quaternion(q.x, q.y, q.z, q.w)
    return Odometry(stamp=stamp_of(msg), frame_id=msg.header.frame_id, child_frame_id=msg.child_frame_id,
                    pose=Pose2D(float(p.x), float(p.y), yaw_from_quaternion(q.x, q.y, q.z, q.w)),
                    v=float(t.linear.x), w=float(t.angular.z), roll=roll, pitch=pitch)


@malformed_as_value_error
def twist_to_twist(msg: Any, stamp: float | None = None) -> Twist:
    """geometry_msgs/Twist (stamped with ``stamp``, e.g. the log time) or TwistStamped (its header)."""
    if hasattr(msg, "twist"):
        return Twist(stamp=stamp_of(msg), v=float(msg.twist.linear.x), w=float(msg.twist.angular.z))
    if stamp is None:
        raise ValueError("a geometry_msgs/Twist has no header: pass its log time as stamp")
    return Twist(stamp=float(stamp), v=float(msg.linear.x), w=float(msg.angular.z))


@malformed_as_value_error
def tf_to_transforms(msg: Any, static: bool) -> list[Transform]:
    """tf2_msgs/TFMessage → one Transform (parent = header.frame_id, child) per entry."""
    out = []
    for ts in msg.transforms:
        tr, q = ts.transform.translation, ts.transform.rotation
        out.append(Transform(parent=ts.header.frame_id.lstrip("/"), child=ts.child_frame_id.lstrip("/"),
                             translation=(float(tr.x), float(tr.y), float(tr.z)),
                             rotation=(float(q.x), float(q.y), float(q.z), float(q.w)),
                             stamp=stamp_of(ts), static=static))
    return out

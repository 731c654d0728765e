"""Target detection per RGB-D frame (thesis 5.3): HSV colour filter → mask on the depth image →
point cloud → voxel down-sampling → DBSCAN → the closest cluster's centroid and bounding box, in
the rover frame and in the odometry frame at the image's time stamp.

Each detection says whether the box is *truncated*: its far side lies beyond ``max_depth``, or a
nearer surface (a vine, a tuft of grass) adjoins it in the image and hides part of it. Such a
view's extent is only a lower bound of the box's size and its centre is biased towards the
visible part, which the tracker must know (a far, half-hidden view and the near, whole view of
one box differ in volume by more than any fixed ratio). Boxes cut by the image border are not
used at all (``closest_whole_cluster``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rowbag.config import TargetsConfig
from rowbag.errors import ConfigError
from rowbag.perceive.depth import depth_to_points
from rowbag.types import CameraIntrinsics, ColorImage, DepthImage, Pose2D, TargetDetection


def colour_mask(rgb: np.ndarray, lower: list[int], upper: list[int]) -> np.ndarray:
    """(H, W) bool mask of pixels inside the OpenCV HSV range (H 0-179). A lower hue above the
    upper hue means the range wraps through red (e.g. 170 → 10)."""
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
    lo, hi = np.asarray(lower, np.uint8), np.asarray(upper, np.uint8)
    if lo[0] <= hi[0]:
        mask = cv2.inRange(hsv, lo, hi)
    else:
        mask = cv2.inRange(hsv, lo, np.array([179, hi[1], hi[2]], np.uint8)) | cv2.inRange(
            hsv, np.array([0, lo[1], lo[2]], np.uint8), hi
        )
    return mask.astype(bool)


def dbscan_labels(points: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """open3d DBSCAN cluster label per point (-1 = noise)."""
    from rowbag.o3d import o3d  # imported on first use: ~1-2 s, not needed by cloud-only replays

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    return np.asarray(pcd.cluster_dbscan(eps=eps, min_points=min_points, print_progress=False))


def project(points_cam: np.ndarray, intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (u, v) of optical-frame points (z > 0)."""
    z = points_cam[:, 2]
    return intr.fx * points_cam[:, 0] / z + intr.cx, intr.fy * points_cam[:, 1] / z + intr.cy


def border_pixels(points_cam: np.ndarray, intr: CameraIntrinsics, margin: float) -> np.ndarray:
    """(N,) bool: the point projects within ``margin`` pixels of the image border."""
    u, v = project(points_cam, intr)
    return (u < margin) | (v < margin) | (u > intr.width - 1 - margin) | (v > intr.height - 1 - margin)


def closest_whole_cluster(
    points: np.ndarray, labels: np.ndarray, on_border: np.ndarray, min_size: int
) -> int | None:
    """Label of the cluster nearest to the origin (ground plane, bounding-box centre) among those
    with at least ``min_size`` points and none on the image border (a cut-off object gives a
    wrong centre and size), or None."""
    keep = labels >= 0
    if not keep.any():
        return None
    ids, counts = np.unique(labels[keep], return_counts=True)
    cut = np.zeros(ids.size, bool)
    cut[np.searchsorted(ids, np.unique(labels[keep & on_border]))] = True
    best, best_d = None, np.inf
    for i in ids[(counts >= min_size) & ~cut]:  # a handful of clusters
        c = points[labels == i]
        centre = 0.5 * (c.min(axis=0) + c.max(axis=0))
        d = float(np.hypot(centre[0], centre[1]))
        if d < best_d:
            best, best_d = int(i), d
    return best


@dataclass(frozen=True)
class ImageRegion:
    """A cluster's pixels: ``mask`` over the image window ``rows`` x ``cols``."""

    mask: np.ndarray
    rows: slice
    cols: slice


def image_region(
    points_cam: np.ndarray, cluster_cam: np.ndarray, intr: CameraIntrinsics, pad: float, margin_px: int
) -> ImageRegion:
    """The pixels of the full-resolution target points ``points_cam`` that lie in the cluster's
    bounding box (optical frame, padded by ``pad``), i.e. the cluster's image region, in a window
    ``margin_px`` larger than their bounding rectangle (clipped to the image)."""
    lo, hi = cluster_cam.min(axis=0) - pad, cluster_cam.max(axis=0) + pad
    inside = points_cam[np.all((points_cam >= lo) & (points_cam <= hi), axis=1)]
    u, v = project(inside, intr)
    u = np.clip(np.rint(u).astype(int), 0, intr.width - 1)
    v = np.clip(np.rint(v).astype(int), 0, intr.height - 1)
    r0, c0 = max(int(v.min()) - margin_px, 0), max(int(u.min()) - margin_px, 0)
    r1, c1 = min(int(v.max()) + margin_px + 1, intr.height), min(int(u.max()) + margin_px + 1, intr.width)
    mask = np.zeros((r1 - r0, c1 - c0), bool)
    mask[v - r0, u - c0] = True
    return ImageRegion(mask, slice(r0, r1), slice(c0, c1))


def truncated_view(
    region: ImageRegion,
    target_mask: np.ndarray,
    depth_m: np.ndarray,
    intr: CameraIntrinsics,
    cam_to_base: np.ndarray,
    box_near: float,
    box_bottom: float,
    cfg: TargetsConfig,
) -> bool:
    """The box is cut off: among the pixels within ``occlusion_ring_px`` of its image region, at
    least ``occlusion_min_pixels`` are either target-coloured beyond ``max_depth`` (the box goes
    on out of range) or an occluder: not target-coloured, ``occlusion_margin`` nearer than the
    box's nearest point (optical z ``box_near``) and ``occluder_min_height`` above its bottom
    (rover-frame z ``box_bottom``). The height test keeps the ground in front of the box, nearer
    but lower, from counting as an occluder."""
    size = 2 * cfg.occlusion_ring_px + 1
    inner = region.mask
    ring = cv2.dilate(inner.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool) & ~inner
    vs, us = np.nonzero(ring)
    vs, us = vs + region.rows.start, us + region.cols.start  # window → image pixels
    z = depth_m[vs, us].astype(np.float64)
    coloured = target_mask[vs, us]
    with np.errstate(invalid="ignore"):  # NaN (no return) is neither beyond nor near
        if np.count_nonzero(coloured & (z > cfg.max_depth)) >= cfg.occlusion_min_pixels:
            return True
        near = ~coloured & (z > 0) & (z < box_near - cfg.occlusion_margin)
    if np.count_nonzero(near) < cfg.occlusion_min_pixels:
        return False
    z, us, vs = z[near], us[near], vs[near]
    pts = np.column_stack([(us - intr.cx) * z / intr.fx, (vs - intr.cy) * z / intr.fy, z])
    height = pts @ np.asarray(cam_to_base[2, :3], np.float64) + float(cam_to_base[2, 3])
    return int(np.count_nonzero(height > box_bottom + cfg.occluder_min_height)) >= cfg.occlusion_min_pixels


def rover_to_odom(p: np.ndarray, pose: Pose2D) -> tuple[float, float, float]:
    """A rover-frame point into the odometry frame given the planar rover pose."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    return (float(pose.x + c * p[0] - s * p[1]), float(pose.y + s * p[0] + c * p[1]), float(p[2]))


def check_config(cfg: TargetsConfig) -> None:
    """Raise ConfigError for values OpenCV / open3d would reject or misread."""
    hsv_max = (179, 255, 255)
    for key in ("hsv_lower", "hsv_upper"):
        v = getattr(cfg, key)
        if len(v) != 3 or any(not 0 <= c <= m for c, m in zip(v, hsv_max)):
            raise ConfigError(f"config key 'targets.{key}' must be [H 0-179, S 0-255, V 0-255], got {v}")
    for key in ("voxel_size", "dbscan_eps", "max_depth", "min_box_side", "occlusion_margin"):
        if not getattr(cfg, key) > 0:
            raise ConfigError(f"config key 'targets.{key}' must be > 0")
    for key in ("dbscan_min_points", "occlusion_ring_px", "occlusion_min_pixels"):
        if getattr(cfg, key) < 1:
            raise ConfigError(f"config key 'targets.{key}' must be >= 1")


class TargetDetector:
    """Finds the closest target-coloured object in an RGB-D frame (depth aligned to colour).
    The bounding box is axis-aligned in the rover frame; the detection is marked truncated when
    the box reaches ``max_depth`` or is partly occluded (see the module doc)."""

    def __init__(self, cfg: TargetsConfig) -> None:
        check_config(cfg)
        self.cfg = cfg

    def detect(
        self,
        rgb: ColorImage,
        depth: DepthImage,
        intr: CameraIntrinsics,
        cam_to_base: np.ndarray,
        odom_pose_at_stamp: Pose2D | None,
    ) -> TargetDetection | None:
        """The closest target, or None. ``position_odom`` is NaN when no pose is given.

        Raises ValueError when colour and depth images differ in size (depth not registered)."""
        cfg = self.cfg
        if rgb.rgb.shape[:2] != depth.depth_m.shape:
            raise ValueError(
                f"colour image {rgb.rgb.shape[1]}x{rgb.rgb.shape[0]} and depth image "
                f"{depth.depth_m.shape[1]}x{depth.depth_m.shape[0]} differ in size (not aligned)"
            )
        mask = colour_mask(rgb.rgb, cfg.hsv_lower, cfg.hsv_upper)
        if int(np.count_nonzero(mask)) < cfg.min_pixels:
            return None
        cam = depth_to_points(depth, intr, mask=mask, max_depth=cfg.max_depth)
        if cam.shape[0] < cfg.min_cluster_points:
            return None
        from rowbag.o3d import o3d  # on first use (see dbscan_labels)

        rot = np.asarray(cam_to_base[:3, :3], np.float64)
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cam.astype(np.float64)))
        reduced = np.asarray(pcd.voxel_down_sample(cfg.voxel_size).points)  # camera frame
        if reduced.shape[0] < cfg.min_cluster_points:
            return None
        base = reduced @ rot.T + np.asarray(cam_to_base[:3, 3], np.float64)
        labels = dbscan_labels(base, cfg.dbscan_eps, cfg.dbscan_min_points)
        on_border = border_pixels(reduced, intr, cfg.border_margin_px)
        best = closest_whole_cluster(base, labels, on_border, cfg.min_cluster_points)
        if best is None:
            return None
        cluster, cluster_cam = base[labels == best], reduced[labels == best]
        truncated = truncated_view(
            image_region(cam, cluster_cam, intr, cfg.voxel_size, cfg.occlusion_ring_px), mask, depth.depth_m, intr, cam_to_base,
            float(cluster_cam[:, 2].min()), float(cluster[:, 2].min()), cfg,
        )
        # Position = centre of the axis-aligned bounding box: unlike the point mean it is not
        # pulled towards the face nearest the camera once a box side is in view.
        lo, hi = cluster.min(axis=0), cluster.max(axis=0)
        centroid, extent = 0.5 * (lo + hi), hi - lo
        pos_odom = (
            rover_to_odom(centroid, odom_pose_at_stamp)
            if odom_pose_at_stamp is not None
            else (math.nan, math.nan, math.nan)
        )
        return TargetDetection(
            stamp=depth.stamp,
            position_rover=tuple(float(v) for v in centroid),
            position_odom=pos_odom,
            extent=tuple(float(v) for v in extent),
            n_points=int(cluster.shape[0]),
            truncated=truncated,
        )

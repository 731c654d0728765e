"""Crop voxels projected along gravity onto the rover's base plane (rover roll / pitch).

On a cross slope or uneven ground the rover rolls, and a vertical canopy wall leans in
base_link by the roll: a wall point ``z`` above the base plane lies ``z tan(roll)`` beside the
wall's foot. The thesis' 2-D grid drops z, so the borders of a 1-2 m canopy move by 2-3 cm per
degree of roll, both the same way, and the lane centre with them. With the rover's attitude
(the odometry orientation, gravity-referenced when an IMU is fused) each crop voxel is moved to
where the vertical through it meets the base plane; its height above that plane is kept.
"""

from __future__ import annotations

import math

import numpy as np

from rowbag.geometry import rpy_matrix
from rowbag.perceive.reduce import VoxelBox


def gravity_shear(roll: float, pitch: float) -> tuple[float, float]:
    """(kx, ky): a point ``z`` above the base plane has its foot at ``(x - kx z, y - ky z)``.

    ``up`` is gravity's up direction in base_link, ``R^T e_z`` for the base_link orientation
    ``R = Ry(pitch) Rx(roll)`` in a level frame (ROS: roll > 0 left side up, pitch > 0 nose down);
    the vertical through a point meets the plane z = 0 after ``z / up_z`` along it."""
    up = rpy_matrix(roll, pitch, 0.0)[2, :]
    return float(up[0] / up[2]), float(up[1] / up[2])


def project_voxels(index: np.ndarray, xy: np.ndarray, box: VoxelBox, shear: tuple[float, float]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Voxels (linear box indices, centroid x, y) moved along gravity onto the base plane:
    each centroid by its voxel centre's height times ``shear``; voxels that leave the box are
    dropped. Returns the new indices and (x, y), float32."""
    nx, ny, nz = box.shape
    res = box.resolution
    iz = index % nz
    z = box.origin[2] + (iz + 0.5) * res
    out = np.empty_like(xy, dtype=np.float32)
    out[:, 0] = xy[:, 0] - shear[0] * z
    out[:, 1] = xy[:, 1] - shear[1] * z
    ix = np.floor((out[:, 0] - box.origin[0]) / res).astype(np.int64)
    iy = np.floor((out[:, 1] - box.origin[1]) / res).astype(np.int64)
    keep = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    return ((ix * ny + iy) * nz + iz)[keep], out[keep]


def tilt_deg(roll: float, pitch: float) -> float:
    """Angle between base_link's z axis and gravity's up, degrees."""
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))))

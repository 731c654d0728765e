"""Vectorised triangle-mesh primitives with per-triangle colour and kind (material).

A :class:`MeshParts` collects boxes, cylinders and height fields as plain numpy arrays; every
triangle carries an RGB colour (what the camera sees) and a kind code (what it is: ground,
trunk, foliage, target, ... — used for LIDAR intensity, collisions and tests).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


class Kind(enum.IntEnum):
    GROUND = 0
    TRUNK = 1
    POLE = 2
    FOLIAGE = 3
    CANOPY = 4  # the closed overhead canopy of a pergola
    GRASS = 5
    OBSTACLE = 6
    TARGET = 7  # fruit box of the target colour
    DECOY = 8  # fruit box of another colour


# LIDAR reflectivity per kind (0-255 like the VLP-16's calibrated intensity)
REFLECTIVITY = np.array([20, 45, 90, 35, 35, 30, 60, 120, 110], np.float32)
# Kinds a rover collides with (grass and leaves are traversable / brushed aside)
SOLID_KINDS = (Kind.TRUNK, Kind.POLE, Kind.OBSTACLE, Kind.TARGET, Kind.DECOY)

_BOX_CORNERS = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], np.float64
) / 2.0
# outward-facing (counter-clockwise seen from outside)
_BOX_TRIS = np.array(
    [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
     [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], np.int64
)


@dataclass
class MeshParts:
    vertices: list[np.ndarray] = field(default_factory=list)
    triangles: list[np.ndarray] = field(default_factory=list)
    colours: list[np.ndarray] = field(default_factory=list)
    kinds: list[np.ndarray] = field(default_factory=list)
    _n_vertices: int = 0

    def add(self, vertices: np.ndarray, triangles: np.ndarray, colours: np.ndarray, kind: Kind) -> None:
        """Append a mesh; ``colours`` is one RGB or one per triangle."""
        n_tri = triangles.shape[0]
        colours = np.broadcast_to(np.asarray(colours, np.float64).reshape(-1, 3), (n_tri, 3))
        self.vertices.append(np.asarray(vertices, np.float64))
        self.triangles.append(triangles + self._n_vertices)
        self.colours.append(np.clip(np.round(colours), 0, 255).astype(np.uint8))
        self.kinds.append(np.full(n_tri, int(kind), np.uint8))
        self._n_vertices += vertices.shape[0]

    def add_boxes(self, centres: np.ndarray, sizes: np.ndarray, yaws: np.ndarray, colours: np.ndarray, kind: Kind) -> None:
        """Boxes (N) with centre (x, y, z), size (along, across, height) and yaw about z."""
        centres = np.asarray(centres, np.float64).reshape(-1, 3)
        if centres.shape[0] == 0:
            return
        n = centres.shape[0]
        sizes = np.broadcast_to(np.asarray(sizes, np.float64).reshape(-1, 3), (n, 3))
        yaws = np.broadcast_to(np.asarray(yaws, np.float64).reshape(-1), (n,))
        local = _BOX_CORNERS[None] * sizes[:, None, :]  # (N, 8, 3)
        c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
        x = c * local[..., 0] - s * local[..., 1]
        y = s * local[..., 0] + c * local[..., 1]
        verts = np.stack([x, y, local[..., 2]], axis=-1) + centres[:, None, :]
        tris = (_BOX_TRIS[None] + 8 * np.arange(n)[:, None, None]).reshape(-1, 3)
        cols = np.repeat(np.broadcast_to(np.asarray(colours, np.float64).reshape(-1, 3), (n, 3)), 12, axis=0)
        self.add(verts.reshape(-1, 3), tris, cols, kind)

    def add_cylinders(self, bases: np.ndarray, radii: np.ndarray, heights: np.ndarray, colours: np.ndarray,
                      kind: Kind, segments: int = 10) -> None:
        """Vertical closed cylinders (N) standing on ``bases`` (x, y, z)."""
        bases = np.asarray(bases, np.float64).reshape(-1, 3)
        if bases.shape[0] == 0:
            return
        n, k = bases.shape[0], segments
        radii = np.broadcast_to(np.asarray(radii, np.float64).reshape(-1), (n,))
        heights = np.broadcast_to(np.asarray(heights, np.float64).reshape(-1), (n,))
        a = 2 * np.pi * np.arange(k) / k
        ring = np.stack([np.cos(a), np.sin(a)], axis=-1)  # (k, 2)
        xy = bases[:, None, :2] + radii[:, None, None] * ring[None]  # (n, k, 2)
        bottom = np.concatenate([xy, np.broadcast_to(bases[:, None, 2:3], (n, k, 1))], axis=-1)
        top = bottom.copy()
        top[..., 2] += heights[:, None]
        centres = np.stack([bases, bases + np.stack([np.zeros(n), np.zeros(n), heights], -1)], axis=1)  # (n, 2, 3)
        verts = np.concatenate([bottom, top, centres], axis=1)  # (n, 2k + 2, 3)
        i = np.arange(k)
        j = (i + 1) % k
        side = np.concatenate([np.stack([i, j, k + j], -1), np.stack([i, k + j, k + i], -1)])
        cap_b = np.stack([np.full(k, 2 * k), j, i], -1)
        cap_t = np.stack([np.full(k, 2 * k + 1), k + i, k + j], -1)
        local = np.concatenate([side, cap_b, cap_t])  # (4k, 3)
        tris = (local[None] + (2 * k + 2) * np.arange(n)[:, None, None]).reshape(-1, 3)
        cols = np.repeat(np.broadcast_to(np.asarray(colours, np.float64).reshape(-1, 3), (n, 3)), 4 * k, axis=0)
        self.add(verts.reshape(-1, 3), tris, cols, kind)

    def add_height_field(self, xs: np.ndarray, ys: np.ndarray, z: np.ndarray, colours: np.ndarray, kind: Kind) -> None:
        """Grid surface z[j, i] at (xs[i], ys[j]); two triangles per cell, facing up."""
        nx, ny = xs.size, ys.size
        gx, gy = np.meshgrid(xs, ys)
        verts = np.stack([gx, gy, z], axis=-1).reshape(-1, 3)
        idx = np.arange(nx * ny).reshape(ny, nx)
        a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
        tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
        self.add(verts, tris, colours, kind)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(vertices float32 (V, 3), triangles uint32 (T, 3), colours uint8 (T, 3), kinds uint8 (T,))."""
        if not self.vertices:
            return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32), np.zeros((0, 3), np.uint8), np.zeros(0, np.uint8)
        return (
            np.concatenate(self.vertices).astype(np.float32),
            np.concatenate(self.triangles).astype(np.uint32),
            np.concatenate(self.colours),
            np.concatenate(self.kinds),
        )

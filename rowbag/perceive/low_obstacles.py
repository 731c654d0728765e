"""Low obstacles (issue 15): solid bodies from ~0.15 m above the local ground, never grass.

Row detection crops everything below ``rows.min_height`` (the thesis' ground crop); this stage
looks at the band below it, in front of the rover, from the same per-point pass:

1. ``band_points``: points of the band box (x up to ``obstacle_low_reach``, |y| up to
   ``obstacle_low_lateral``, z from ``obstacle_low_floor`` to ``min_height``), taken from the
   voxel units the reduction computed anyway (one ``cv2.inRange``, no second transform).
2. ``local_ground``: the ground height per grid cell, not a plane: the lowest point of each
   cell, the second-lowest of those per tile (``obstacle_ground_tile``), tiles higher than a
   neighbour by more than ``obstacle_ground_step`` (a body's top) clipped to it, bilinear
   between tiles. Tiles without data that connect to the rover's footprint (a LIDAR's blind
   zone: its lowest beam may land on a body's top, not on the ground beside it) are at most
   base_link z = 0 plus ``obstacle_ground_blind_grade`` per metre ahead, so the body's top is
   clipped like any tile above its neighbour. Points ``obstacle_ground_clearance`` above the
   ground are candidates.
3. ``solid_faces``: surface continuity as the sensor sees it. Candidates are binned by azimuth
   and elevation from the sensor (``obstacle_face_bin_deg``); the nearest per bin is the visible
   front. A solid face is a run of bins along one elevation row whose fronts change by less than
   ``obstacle_face_step`` (+ ``obstacle_face_step_per_m`` per metre of range) between neighbours
   (up to ``obstacle_face_max_gap`` empty bins bridged), that is smooth on average
   (``obstacle_face_roughness``) and spans ``obstacle_min_face_width`` across. Grass blades
   (<= 2 cm) give fronts that jump from blade to blade, even in dense patches; a box, a stone,
   a lying person or a post give continuous fronts. The run's points are obstacles when it
   reaches ``obstacle_min_body_height`` above the ground.
4. See-through: a solid face that rises from the ground hides everything behind it along the
   rays below its own row; a weed clump or a grass patch does not (its leaves cover about half
   of its outline). A run is vegetation when, in more than ``obstacle_face_max_see_through`` of
   its inner azimuth bins, a band point (ground or not) lies in a lower elevation bin farther
   than the run's front by the step tolerance + ``obstacle_see_through_margin`` x range.
5. Range-growing noise (a stereo camera's depth: std ~ r^2) is measured from the cloud itself,
   not from a sensor type: ``range_noise`` compares the ground's range scatter between
   neighbouring bins at 3-4.5 m with that at 1.5-2.5 m. Where it grows with range, that
   coefficient x ``obstacle_face_noise_scale`` joins ``obstacle_face_step_per_m2`` for the frame
   and far fronts take the median over ``obstacle_face_smooth_rows`` elevation bins of their
   column (per-pixel noise averages out on a face; a vertical blade keeps its own depth).
   There, a face's points are reported at that smoothed range (``obstacle_face_project``: the
   NMPC keeps R from the face, not from its noisiest pixels), and an occluder must be nearer
   than the fronts on both sides (``obstacle_occluder_both_sides``: the near corner of a stone
   or an oblique box is a V of fronts, not a blade). LIDAR clouds give 0: unchanged.
6. ``grow_bodies``: the points of a solid face are extended to the candidates connected to them
   through ``obstacle_body_grow_cell`` grid cells, up to ``obstacle_body_grow`` away: a blade in
   front of a box or a sparse pixel column splits its face into runs of which only some pass, and
   the NMPC keeps its distance R from the points it is given, not from the body.

All steps are vectorised numpy / OpenCV on the band's points (a few thousand above the ground).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from rowbag.config import RowsConfig
from rowbag.perceive import lines


@dataclass(frozen=True)
class Band:
    """The low band box in voxel units of the reduction's lattice (``reduce.voxel_units``)."""

    lo: tuple[float, float, float]  # inclusive, voxel units (with the reduction's offset)
    hi: tuple[float, float, float]  # exclusive
    origin: tuple[float, float, float]  # rover-frame metres of voxel unit 0 (minus the offset)
    resolution: float
    offset: float

    @classmethod
    def from_config(cls, cfg: RowsConfig, box_origin: tuple[float, float, float], resolution: float,
                    offset: float) -> Band:
        def units(value: float, axis: int) -> float:
            return (value - box_origin[axis]) / resolution + offset

        lo = (units(max(cfg.min_x, 0.0), 0), units(-cfg.obstacle_low_lateral, 1), units(cfg.obstacle_low_floor, 2))
        top = cfg.obstacle_solid_min_height if cfg.obstacle_low else cfg.min_height
        hi = (units(cfg.obstacle_low_reach, 0), units(cfg.obstacle_low_lateral, 1), units(top, 2))
        return cls(lo, hi, box_origin, resolution, offset)


def band_points(q: np.ndarray, band: Band, max_points: int = 0) -> np.ndarray:
    """(K, 3) float32 rover-frame points of the band, from (N, 1, 3) float32 voxel units. Clouds
    of more than ``max_points`` points (> 0) are scanned with a regular stride: every k-th
    point, which for a flattened camera image keeps every image row and every k-th column."""
    if q.shape[0] == 0 or band.hi[2] <= band.lo[2]:
        return np.zeros((0, 3), np.float32)
    # one 12-byte item per point: strided copies and gathers of whole points, not of 3 floats each
    items = np.ascontiguousarray(q, dtype=np.float32).reshape(-1, 3).view(np.dtype((np.void, 12))).reshape(-1)
    if 0 < max_points < q.shape[0]:
        items = items[:: -(-q.shape[0] // max_points)].copy()
    units = items.view(np.float32).reshape(-1, 1, 3)
    # inRange is inclusive at both ends; the top face belongs to the voxels above
    hi = (band.hi[0], band.hi[1], float(np.nextafter(np.float32(band.hi[2]), np.float32(-np.inf))))
    # a bool mask of whole 12-byte items: the band's points come in runs (image rows), which a
    # boolean index copies ~4x faster than np.flatnonzero + np.take, and ~10x faster than items[index]
    picked = items[cv2.inRange(units, band.lo, hi).ravel() != 0]
    if picked.size == 0:
        return np.zeros((0, 3), np.float32)
    picked = picked.view(np.float32).reshape(-1, 1, 3)
    r = band.resolution
    shift = np.asarray(band.origin) - band.offset * r
    affine = np.array([[r, 0, 0, shift[0]], [0, r, 0, shift[1]], [0, 0, r, shift[2]]], np.float32)
    return cv2.transform(picked, affine).reshape(-1, 3)


_K3 = np.ones((3, 3), np.uint8)


def _cell_index(v: np.ndarray, n: int) -> np.ndarray:
    """``v`` truncated to int32 and clipped to 0..n-1: np.clip's values without its wrapper's cost."""
    i = v.astype(np.int32)
    np.maximum(i, 0, out=i)
    np.minimum(i, n - 1, out=i)
    return i


@dataclass
class Ground:
    """Local ground height on the band's (x, y) cell lattice."""

    height: np.ndarray  # (nx, ny) float32 m, rover frame
    x0: float
    y0: float
    cell: float

    def at(self, xy: np.ndarray) -> np.ndarray:
        nx, ny = self.height.shape
        i = _cell_index((xy[:, 0] - self.x0) / self.cell, nx)
        j = _cell_index((xy[:, 1] - self.y0) / self.cell, ny)
        i *= ny
        i += j
        return self.height.ravel()[i]  # a flat int32 index: ~3x cheaper than height[i, j]


def local_ground(points: np.ndarray, cfg: RowsConfig, x0: float, y0: float, x1: float, y1: float,
                 cell: float = 0.05, layer: float = 0.025, top: float = 0.5) -> Ground | None:
    """Ground height per ``cell`` of [x0, x1) x [y0, y1) from the band points (see module doc):
    cell bottoms on ``layer`` steps (points above ``top`` are never ground), per tile the
    second-lowest, bodies' tops clipped."""
    if points.shape[0] == 0:
        return None
    tile = max(1, int(round(cfg.obstacle_ground_tile / cell)))
    nx = int(math.ceil((x1 - x0) / (cell * tile))) * tile
    ny = int(math.ceil((y1 - y0) / (cell * tile))) * tile
    z0 = float(cfg.obstacle_low_floor)
    nz = max(2, int(math.ceil((top - z0) / layer)))
    i = _cell_index((points[:, 0] - x0) / cell, nx)
    j = _cell_index((points[:, 1] - y0) / cell, ny)
    k = _cell_index((points[:, 2] - z0) / layer, nz)
    k[~(points[:, 2] < top)] = nz  # never ground: layer nz leaves the minimum below as it is
    # each cell's lowest layer (nz: none), a minimum per cell: ~15x cheaper than an occupancy
    # array of (cells, layers) and its any / argmax
    lowest = np.full(nx * ny, nz, np.int32)
    np.minimum.at(lowest, (i * ny + j).astype(np.intp), k)
    bottom = np.where(lowest < nz, lowest * layer + z0 + layer / 2, np.nan).astype(np.float32)
    # per tile: the second-lowest cell bottom (one noisy low cell does not sink the ground)
    tiles = bottom.reshape(nx // tile, tile, ny // tile, tile).transpose(0, 2, 1, 3).reshape(nx // tile, ny // tile, -1)
    n_seen = np.isfinite(tiles).sum(axis=2)
    g = np.partition(np.where(np.isfinite(tiles), tiles, np.float32(np.inf)), 1, axis=2)[..., 1]
    g[n_seen < 2] = np.nan
    if not np.isfinite(g).any():
        return None
    blind = _blind_bound(g, cfg, x0, y0, cell * tile)
    g = _fill(g)
    if blind is not None:  # the blind zone is not raised onto a body's top beyond it
        g = np.minimum(g, blind)
    # a tile higher than a neighbour by more than the step is a body's top, not ground
    lower = cv2.erode(g, _K3, borderType=cv2.BORDER_REPLICATE)
    g = np.minimum(g, lower + np.float32(cfg.obstacle_ground_step))
    height = cv2.resize(g, (ny, nx), interpolation=cv2.INTER_LINEAR)
    return Ground(height, x0, y0, cell)


def _blind_bound(g: np.ndarray, cfg: RowsConfig, x0: float, y0: float, size: float) -> np.ndarray | None:
    """(nx, ny) upper bound of the ground on the tiles without data (NaN in ``g``) that connect
    to the rover's footprint, the sensor's blind zone around it: base_link z = 0 at the
    footprint (the rover stands there), rising by ``obstacle_ground_blind_grade`` per metre
    ahead of it; +inf elsewhere. None: off, or no such tile."""
    grade = cfg.obstacle_ground_blind_grade
    if grade < 0.0 or x0 >= cfg.footprint_half_length:  # off, or the grid starts beyond the footprint
        return None
    nx, ny = g.shape
    # the tiles overlapping the footprint (x from x0, |y| < footprint_half_width)
    i1 = min(nx, max(1, int(math.ceil((cfg.footprint_half_length - x0) / size))))
    j0 = max(0, int(math.floor((-cfg.footprint_half_width - y0) / size)))
    j1 = min(ny, int(math.ceil((cfg.footprint_half_width - y0) / size)))
    empty = np.isnan(g)
    if not empty[:i1, j0:j1].any():
        return None
    n, label = cv2.connectedComponents(empty.view(np.uint8), connectivity=4)
    linked = np.zeros(n, bool)
    linked[label[:i1, j0:j1][empty[:i1, j0:j1]]] = True
    zone = linked[label] & empty
    ahead = np.maximum(x0 + (np.arange(nx, dtype=np.float32) + 0.5) * size - cfg.footprint_half_length, 0.0)
    return np.where(zone, np.float32(grade) * ahead[:, None], np.float32(np.inf)).astype(np.float32)


def _fill(g: np.ndarray) -> np.ndarray:
    """Tiles without data take the lowest of their known neighbours (repeated), else the median."""
    g = g.copy()
    missing = ~np.isfinite(g)
    for _ in range(4):
        if not missing.any():
            return g
        big = np.where(missing, np.float32(1e6), g)
        low = cv2.erode(big, _K3, borderType=cv2.BORDER_REPLICATE)
        fill = missing & (low < 1e5)
        g[fill] = low[fill]
        missing &= ~fill  # the filled tiles are finite now
    g[~np.isfinite(g)] = np.float32(lines.median(g[~np.isnan(g)]))  # np.nanmedian's value, ~4x cheaper
    return g


def solid_faces(points: np.ndarray, height: np.ndarray, sensor: np.ndarray, cfg: RowsConfig,
                behind: np.ndarray | None = None, behind_keep: np.ndarray | None = None,
                smooth_rows: int = 0, noise_m2: float = 0.0,
                behind_xy: tuple[np.ndarray, np.ndarray] | None = None,
                face_range: np.ndarray | None = None) -> np.ndarray:
    """Mask of the candidate ``points`` (K, 3) on a continuous front face of a body reaching
    ``obstacle_min_body_height`` (``height``: above the local ground); see the module doc.
    ``behind``: (G, 3) further band points that may show through a face (those of
    ``behind_keep``, a (G,) mask, if given: the ground). ``noise_m2``: the frame's
    ``range_noise``; > 0 with ``smooth_rows``: fronts where it matters take ``_column_median``,
    and (``obstacle_occluder_both_sides``) an occluder must be nearer than both sides' fronts.
    ``behind_xy``: ``behind``'s x and y less the sensor's, float32, if the caller has them.
    ``face_range``: a (K,) array filled with each face point's range from the sensor in its bin's
    smoothed front where one was taken, its own range elsewhere."""
    if points.shape[0] < 2:
        return np.zeros(points.shape[0], bool)
    d = points.astype(np.float64) - sensor
    r = np.hypot(d[:, 0], d[:, 1])
    step = math.radians(cfg.obstacle_face_bin_deg)
    az = np.floor(np.arctan2(d[:, 1], d[:, 0]) / step).astype(np.int64)
    u = np.arctan2(d[:, 2], r) / step
    phase = _edge_phase(u)
    el = np.floor(u - phase).astype(np.int64)
    origin = (int(az.min()), int(el.min()))
    az -= origin[0]
    el -= origin[1]
    na = int(az.max()) + 3
    key = el * na + az
    ne = int(el.max()) + 1
    # the nearest point of each bin is its visible front (of equal ranges the first point, as a
    # stable sort by bin and range would take): minima per bin instead of that sort
    front = np.full(ne * na, _EMPTY)
    np.minimum.at(front, key, r)
    tied = np.flatnonzero(r == front[key])
    first_of = np.full(ne * na, points.shape[0], np.intp)
    np.minimum.at(first_of, key[tied], tied)
    first = first_of[first_of < points.shape[0]]
    top = np.full(ne * na, -np.inf)  # height of each bin's front above the ground
    top[key[first]] = height[first]
    front = front.reshape(ne, na)
    top = top.reshape(ne, na)

    def farthest(lo: int, hi: int, near: float) -> np.ndarray:
        """(ne, hi - lo + 1) range of the farthest point (candidate or ``behind``) at or below
        each elevation bin of the azimuth columns lo..hi (a cumulative max); ``near``: nothing
        nearer than this can show through."""
        inside = np.flatnonzero((az >= lo) & (az <= hi))
        ce, cr, ca = el[inside], r[inside], az[inside] - lo
        if behind is not None and behind.shape[0]:
            if behind_xy is None:
                gx = behind[:, 0] - np.float32(sensor[0])
                gy = behind[:, 1] - np.float32(sensor[1])
            else:
                gx, gy = behind_xy
            a0, a1 = (lo + origin[0]) * step - 1e-4, (hi + 1 + origin[0]) * step + 1e-4
            if -math.pi / 2 < a0 and a1 < math.pi / 2:  # the columns' wedge: no angles for the rest
                # the wedge first (it keeps few points), the other tests on those: the same set
                t = np.multiply(gx, np.float32(math.tan(a0)))
                m = gy >= t
                np.multiply(gx, np.float32(math.tan(a1)), out=t)
                m &= gy <= t
                m &= gx > 0
                if behind_keep is not None:
                    m &= behind_keep
                sub = np.flatnonzero(m)
                sx, sy = np.take(gx, sub), np.take(gy, sub)
                sub = np.compress(np.abs(sx) + np.abs(sy) > np.float32(near), sub)  # >= the range: a cheap first cut
            else:
                m = np.abs(gx) + np.abs(gy) > np.float32(near)  # >= the range: a cheap first cut
                if behind_keep is not None:
                    m &= behind_keep
                sub = np.flatnonzero(m)
            g = np.take(behind, sub, axis=0).astype(np.float64) - sensor
            gr = np.hypot(g[:, 0], g[:, 1])
            ga = np.floor(np.arctan2(g[:, 1], g[:, 0]) / step).astype(np.int64) - origin[0]
            ge = np.floor(np.arctan2(g[:, 2], gr) / step - phase).astype(np.int64) - origin[1]
            ok = (gr > near) & (ga >= lo) & (ga <= hi) & (ge < ne)
            ce = np.concatenate([ce, np.maximum(ge[ok], 0)])
            cr = np.concatenate([cr, gr[ok]])
            ca = np.concatenate([ca, ga[ok] - lo])
        w = hi - lo + 1
        far = np.zeros(ne * w)
        np.maximum.at(far, ce * w + ca, cr)  # flat: numpy's fast path for ufunc.at (~3x the 2-D index)
        return np.maximum.accumulate(far.reshape(ne, w), axis=0)

    smoothed = smooth_rows > 0 and noise_m2 > 0.0
    fronts = _without_occluders(front, cfg, both_sides=smoothed and cfg.obstacle_occluder_both_sides)
    if smoothed:
        # where the estimated noise is at least half the constant step tolerance
        fronts = _column_median(fronts, smooth_rows, math.sqrt(0.5 * cfg.obstacle_face_step / noise_m2))
    face_bins = _runs(fronts, top, step, cfg, farthest)
    # every candidate of a face bin near that bin's front belongs to the face
    tol = _step_tol(r, cfg)
    on = face_bins.ravel()[key] & (np.abs(r - front.ravel()[key]) <= tol)
    if face_range is not None:
        face_range[:] = r
        if smoothed:
            at = fronts.ravel()[key]
            np.copyto(face_range, at, where=on & (at < _EMPTY))
    return on


_EMPTY = 1e9  # front range of a bin without candidates
_PHASES = 256  # resolution of the bin-edge phase
_MIN_GAP = 13  # phases (~0.05 bin): a shorter largest gap means evenly spread elevations


def _edge_phase(u: np.ndarray) -> float:
    """Where, within a bin (0-1), the elevation bin edges go for elevations ``u`` (in bins): the
    middle of the widest gap between their fractional parts. A LIDAR's rings have a few fixed
    elevations (a Velodyne's odd whole degrees are whole multiples of the 0.25 deg bin, an OS1-64's
    every seventh beam): an edge on a ring would scatter it by round-off over two bin rows, each
    with gaps. A camera's elevations spread evenly (no gap of ``_MIN_GAP``): edges at 0."""
    frac = u - np.floor(u)
    hist = np.bincount(np.minimum((frac * _PHASES).astype(np.intp), _PHASES - 1), minlength=_PHASES)
    full = np.flatnonzero(hist)
    if full.size == 0:
        return 0.0
    gaps = np.diff(np.append(full, full[0] + _PHASES)) - 1  # empty phases after each full one, circular
    k = int(np.argmax(gaps))
    if gaps[k] < _MIN_GAP:
        return 0.0
    return float(((full[k] + 1 + gaps[k] / 2.0) % _PHASES) / _PHASES)


def _column_median(front: np.ndarray, k: int, r_min: float) -> np.ndarray:
    """Each non-empty front at least ``r_min`` away replaced by the median of the non-empty fronts
    within ``k`` elevation bins of it in its column: per-pixel depth noise averages out on a face,
    a vertical blade keeps its own depth."""
    ne, na = front.shape
    e, a = np.nonzero((front < _EMPTY) & (front >= r_min))
    if e.size == 0:
        return front
    off = np.arange(-k, k + 1)
    ee = e[:, None] + off[None, :]
    ok = (ee >= 0) & (ee < ne)
    vals = np.where(ok, front[np.clip(ee, 0, ne - 1), a[:, None]], _EMPTY)
    vals.sort(axis=1)
    n = (vals < _EMPTY).sum(axis=1)
    lo = vals[np.arange(e.size), (n - 1) // 2]
    hi = vals[np.arange(e.size), n // 2]
    out = front.copy()
    out[e, a] = 0.5 * (lo + hi)
    return out


def _step_tol(r: np.ndarray, cfg: RowsConfig) -> np.ndarray:
    """Largest step between neighbouring fronts of one face at range ``r`` (m)."""
    return cfg.obstacle_face_step + (cfg.obstacle_face_step_per_m + cfg.obstacle_face_step_per_m2 * r) * r


def _without_occluders(front: np.ndarray, cfg: RowsConfig, both_sides: bool = False) -> np.ndarray:
    """Fronts with narrow near dips emptied: a blade in front of a box hides one or two bins of
    its face; a bin nearer by more than the step tolerance than the farthest front within
    ``obstacle_face_max_gap`` bins on either side is such an occluder (the run then bridges it).
    ``both_sides``: nearer than the farthest front on the left and than that on the right, so
    the near corner of an oblique body (a V of fronts) is kept."""
    g = cfg.obstacle_face_max_gap
    if g <= 0 or front.shape[1] < 3:
        return front
    f = np.where(front < _EMPTY, front, 0.0).astype(np.float32)
    if both_sides:
        side = np.ones((1, g + 1), np.uint8)
        left, right = side.copy(), side
        left[0, g] = 0  # with the anchor at g: columns x - g .. x - 1
        right[0, 0] = 0  # with the anchor at 0: columns x + 1 .. x + g
        far = np.minimum(cv2.dilate(f, left, anchor=(g, 0), borderType=cv2.BORDER_CONSTANT, borderValue=0),
                         cv2.dilate(f, right, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=0))
    else:
        far = cv2.dilate(f, np.ones((1, 2 * g + 1), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    tol = _step_tol(far, cfg)
    return np.where((front < _EMPTY) & (f < far - tol), _EMPTY, front)


def _runs(front: np.ndarray, top: np.ndarray, step: float, cfg: RowsConfig,
          farthest: Callable[[int, int, float], np.ndarray] | None = None) -> np.ndarray:
    """(ne, na) mask of the bins in a continuous run wide and high enough, not seen through
    (``solid_faces``; ``farthest``: its cumulative farthest ranges per azimuth column)."""
    ne, na = front.shape
    e, a = np.nonzero(front < _EMPTY)  # raster order: a run is contiguous along a within a row
    if e.size == 0:
        return np.zeros((ne, na), bool)
    r = front[e, a]
    tol = _step_tol(r, cfg)
    # a bin continues the run of the previous bin with a return in its row when at most
    # obstacle_face_max_gap empty bins lie between them and their fronts are close
    cont = np.zeros(e.size, bool)
    cont[1:] = ((e[1:] == e[:-1]) & (a[1:] - a[:-1] <= cfg.obstacle_face_max_gap + 1)
                & (np.abs(r[1:] - r[:-1]) <= tol[:-1]))
    run = np.cumsum(~cont) - 1
    starts = np.flatnonzero(~cont)
    n_bins = np.empty(starts.size, starts.dtype)
    n_bins[:-1] = starts[1:] - starts[:-1]
    n_bins[-1] = e.size - starts[-1]
    width = (np.maximum.reduceat(a, starts) - np.minimum.reduceat(a, starts) + 1).astype(np.float64)
    r_mean = np.add.reduceat(r, starts) / n_bins
    # roughness: mean |step| between linked fronts (a box face: depth noise; a weed clump or
    # grass: leaves at random depths within the step tolerance)
    step_abs = np.where(cont, np.abs(r - np.concatenate((r[:1], r[:-1]))), 0.0)
    rough = np.add.reduceat(step_abs, starts) / np.maximum(n_bins - 1, 1)
    # jumps: links that step more than sensor noise does on a face (grass: blade to blade)
    jump_tol = cfg.obstacle_face_jump + 0.5 * cfg.obstacle_face_step_per_m2 * r * r
    jumps = np.add.reduceat((step_abs > jump_tol).astype(np.float64), starts) / np.maximum(n_bins - 1, 1)
    high = np.maximum.reduceat(top[e, a], starts)
    wide = ((width * step * r_mean >= cfg.obstacle_min_face_width) & (high >= cfg.obstacle_min_body_height)
            & (n_bins >= cfg.obstacle_face_min_bins) & (jumps <= cfg.obstacle_face_max_jumps)
            & (rough <= cfg.obstacle_face_roughness + cfg.obstacle_face_roughness_per_m * r_mean
               + 0.5 * cfg.obstacle_face_step_per_m2 * r_mean * r_mean))
    if farthest is not None and cfg.obstacle_face_max_see_through < 1.0 and wide.any():
        wide &= ~_seen_through(e, a, r, run, wide, farthest, cfg)
    out = np.zeros((ne, na), bool)
    out[e, a] = wide[run]
    return out


def _seen_through(e: np.ndarray, a: np.ndarray, r: np.ndarray, run: np.ndarray, test: np.ndarray,
                  farthest: Callable[[int, int, float], np.ndarray], cfg: RowsConfig) -> np.ndarray:
    """Per run (``test``: the runs to look at), whether more than ``obstacle_face_max_see_through``
    of its inner azimuth bins (the span without its end bins, empty bins included: they carry the
    front of the bin before) show a point farther than the front in a lower elevation bin."""
    idx = np.flatnonzero(test[run])
    ei, ai, ri, ru = e[idx], a[idx], r[idx], run[idx]
    new_run = ru[1:] != ru[:-1]
    cnt = np.ones(idx.size, np.int64)  # each bin and the empty ones after it in its run
    cnt[:-1] = np.where(new_run, 1, ai[1:] - ai[:-1])
    rep = np.repeat(np.arange(idx.size), cnt)
    span_a = ai[rep] + (np.arange(rep.size) - np.repeat(np.cumsum(cnt) - cnt, cnt))
    span_r, span_e, span_run = ri[rep], ei[rep], ru[rep]
    # inner: not the first or last bin of its run's span, with an elevation bin below
    inner = span_e > 0
    edge = np.flatnonzero(span_run[1:] != span_run[:-1])
    inner[0] = inner[-1] = False
    inner[edge] = inner[edge + 1] = False
    k = np.flatnonzero(inner)
    n_runs = int(run[-1]) + 1
    n_inner = np.bincount(span_run[k], minlength=n_runs)
    if k.size == 0:
        return np.zeros(n_runs, bool)
    lo = int(span_a[k].min())
    far = farthest(lo, int(span_a[k].max()), float(span_r[k].min()))
    rk = span_r[k]
    seen = far[span_e[k] - 1, span_a[k] - lo] > rk + _step_tol(rk, cfg) + cfg.obstacle_see_through_margin * rk
    n_seen = np.bincount(span_run[k[seen]], minlength=n_runs)
    return (n_inner > 0) & (n_seen > cfg.obstacle_face_max_see_through * n_inner)


NOISE_NEAR = (1.5, 2.5)  # m; ranges of the ground links for the near and far scatter of range_noise
NOISE_FAR = (3.0, 4.5)
NOISE_MIN_LINKS = 12  # links each range needs for an estimate
NOISE_GROWTH = 2.0  # the far scatter must be at least this times the near one (stereo: ~3)


def range_noise(band: np.ndarray, ground: np.ndarray, sensor: np.ndarray, cfg: RowsConfig,
                band_xy: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """Coefficient (m per m^2 of range, >= 0, at most ``obstacle_face_noise_max``) of the part of
    the ground points' (``band`` (K, 3) where ``ground``) range scatter that grows with range
    squared: the median |range step| between neighbouring points of one elevation bin row
    (flat ground keeps its range along a row, so the step is sensor noise) at 3-4.5 m less that at
    1.5-2.5 m, over the difference of their squared ranges, if it is at least ``NOISE_GROWTH``
    times that. A stereo camera's depth noise grows with range squared (D435: ~0.005); a LIDAR's
    does not, and grass on the ground scatters it about as much near as far: both give 0. 0
    without enough links in either range. ``band_xy``: ``band``'s x and y less the sensor's,
    float32, if the caller has them."""
    if band_xy is None:
        x = band[:, 0] - np.float32(sensor[0])
        ay = np.abs(band[:, 1] - np.float32(sensor[1]))
    else:
        x, ay = band_xy[0], np.abs(band_xy[1])
    # a wedge ahead; near, where the ground is dense, a narrower one (time)
    # in place: two float32 and a few bool temporaries over the whole band instead of a dozen
    t = np.multiply(x, 0.5, dtype=np.float32)
    wedge = ay < t
    wedge &= x >= NOISE_FAR[0] - 0.1
    wedge &= x < NOISE_FAR[1]
    np.multiply(x, 0.15, out=t)
    near = ay < t
    near &= x >= NOISE_NEAR[0] - 0.1
    near &= x < NOISE_NEAR[1]
    wedge |= near
    wedge &= ground
    sel = np.flatnonzero(wedge)
    if sel.size < 2 * NOISE_MIN_LINKS:
        return 0.0
    d = np.take(band, sel, axis=0).astype(np.float64) - sensor
    r = np.hypot(d[:, 0], d[:, 1])
    step = math.radians(cfg.obstacle_face_bin_deg)
    az = np.arctan2(d[:, 1], d[:, 0]) / step  # in bins, within +-90 deg
    el = np.floor(np.arctan2(d[:, 2], r) / step)
    order = np.argsort(el * 1e4 + az)  # rows, each by azimuth
    az, el, r = az[order], el[order], r[order]
    da = az[1:] - az[:-1]
    link = (el[1:] == el[:-1]) & (da > 0.5) & (da <= cfg.obstacle_face_max_gap + 1)
    dr, rl = np.abs(r[1:] - r[:-1])[link], r[1:][link]
    near = (rl >= NOISE_NEAR[0]) & (rl < NOISE_NEAR[1])
    far = (rl >= NOISE_FAR[0]) & (rl < NOISE_FAR[1])
    if near.sum() < NOISE_MIN_LINKS or far.sum() < NOISE_MIN_LINKS:
        return 0.0
    s_near, s_far = float(lines.median(dr[near])), float(lines.median(dr[far]))  # np.median's values
    if s_far < NOISE_GROWTH * s_near:  # not growing with range (a LIDAR; grass)
        return 0.0
    r2n, r2f = lines.median(rl[near]) ** 2, lines.median(rl[far]) ** 2
    k = (s_far - s_near) / (r2f - r2n)
    return float(min(max(k, 0.0), cfg.obstacle_face_noise_max))


def heights(band: np.ndarray, cfg: RowsConfig) -> np.ndarray | None:
    """(K,) float32 height of each band point above the local ground (None: no ground)."""
    if band.shape[0] == 0:
        return None
    # the ground from at most ~8000 points (a cell's lowest of fewer samples is still the ground)
    sample = band[:: max(1, band.shape[0] // 8000)]
    ground = local_ground(sample, cfg, max(cfg.min_x, 0.0), -cfg.obstacle_low_lateral, cfg.obstacle_low_reach,
                          cfg.obstacle_low_lateral)
    if ground is None:
        return None
    return band[:, 2] - ground.at(band)


def low_obstacles(band: np.ndarray, h: np.ndarray | None, sensor_xyz: np.ndarray, cfg: RowsConfig,
                  lane: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """(M, 2) float32 rover-frame (x, y) of the band points on solid low bodies (``h``: their
    ``heights``); ``lane``: a mask of the (K, 2) points worth testing (those inside the lane), to
    save time."""
    if band.shape[0] == 0 or h is None:
        return np.zeros((0, 2), np.float32)
    cand = np.flatnonzero(h >= cfg.obstacle_ground_clearance)
    # rows of (K, 3) arrays by np.take / np.compress: the same rows, several times faster
    pts = np.take(band, cand, axis=0)
    if lane is not None and cand.size:
        keep = lane(pts[:, :2])
        cand, pts = cand[keep], np.compress(keep, pts, axis=0)
    ground = h < cfg.obstacle_ground_clearance
    sensor = np.asarray(sensor_xyz, np.float64)
    # the band's x, y from the sensor, once for range_noise and the see-through test
    rel = (band[:, 0] - np.float32(sensor[0]), band[:, 1] - np.float32(sensor[1]))
    k2 = 0.0
    if (cfg.obstacle_face_noise_scale > 0.0 or cfg.obstacle_face_smooth_rows > 0) and cand.size:
        k2 = range_noise(band, ground, sensor, cfg, rel)
    if k2 > 0.0:  # the frame's own stereo-like noise widens the face tolerances, and faces jump more
        cfg = dataclasses.replace(cfg, obstacle_face_step_per_m2=cfg.obstacle_face_step_per_m2 + cfg.obstacle_face_noise_scale * k2,
                                  obstacle_face_max_jumps=cfg.obstacle_face_max_jumps_noisy)
    h_cand = np.take(h, cand)
    face_range = np.empty(pts.shape[0]) if cfg.obstacle_face_project and k2 > 0.0 else None
    face = solid_faces(pts, h_cand, sensor, cfg, band, ground, cfg.obstacle_face_smooth_rows, k2, rel, face_range)
    if face_range is not None and face.any():
        # noisy stereo faces: each face point moved along its ray to the face's smoothed range
        d = pts[:, :2].astype(np.float64) - sensor[:2]
        r = np.hypot(d[:, 0], d[:, 1])
        scale = np.divide(face_range, r, out=np.ones_like(r), where=face & (r > 0.0))
        pts = pts.copy()
        pts[:, :2] = (sensor[:2] + d * scale[:, None]).astype(np.float32)
    face = grow_bodies(pts[:, :2], h_cand, face, cfg.obstacle_body_grow, cfg.obstacle_body_grow_cell,
                       cfg.obstacle_min_body_height, sensor[:2], cfg.obstacle_face_step, cfg.obstacle_body_grow_range)
    return np.compress(face, pts, axis=0)[:, :2].astype(np.float32)


def grow_bodies(xy: np.ndarray, height: np.ndarray, face: np.ndarray, grow: float, cell: float,
                min_height: float, sensor_xy: np.ndarray | None = None, near_tol: float = 0.0,
                max_range: float = math.inf) -> np.ndarray:
    """``face`` (K,) extended to the candidates ``xy`` (K, 2) connected to a face point through
    grid cells of ``cell`` m that hold a candidate ``min_height`` above the ground (``height``;
    not ground noise beside the body), up to ``grow`` m from it: the parts of a body whose face was
    not one continuous run (a blade in front of it, a sparse column) and its top, so the points
    cover the body's footprint, not only the piece of face that passed the test. With
    ``sensor_xy``, candidates nearer the sensor than the face within ``grow`` of them (per cell
    the mean range of its face points), by more than ``near_tol``, are not grown: a face is the
    body's visible front, so what lies in front of it is something else (a camera's flying pixels
    at the body's edge, a blade); only faces within ``max_range`` of it grow (a stereo camera's
    far faces are spread in depth by its noise)."""
    steps = int(math.ceil(grow / cell - 1e-9)) if grow > 0.0 and cell > 0.0 else 0
    if steps == 0 or not face.any():
        return face
    seed_mask = face
    ranges = None if sensor_xy is None else np.hypot(xy[:, 0] - sensor_xy[0], xy[:, 1] - sensor_xy[1])
    if ranges is not None and math.isfinite(max_range):
        seed_mask = face & (ranges <= max_range)
    if not seed_mask.any():
        return face
    seeds = np.compress(seed_mask, xy, axis=0)
    lo = seeds.min(axis=0) - grow
    hi = seeds.max(axis=0) + grow
    near = np.flatnonzero((xy[:, 0] >= lo[0]) & (xy[:, 0] <= hi[0]) & (xy[:, 1] >= lo[1]) & (xy[:, 1] <= hi[1]))
    sub = np.take(xy, near, axis=0)
    ij = np.floor((sub - lo) / cell).astype(np.int64)
    shape = (int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1)
    sub_face = seed_mask[near]
    allowed = np.take(height, near) >= min_height
    if ranges is not None:
        r = np.take(ranges, near).astype(np.float32)
        # per cell: the mean range of its face points (depth noise averages out), then the nearest
        # such mean within grow
        flat = ij[sub_face, 0] * shape[1] + ij[sub_face, 1]
        n = np.bincount(flat, minlength=shape[0] * shape[1])
        total = np.bincount(flat, weights=r[sub_face], minlength=shape[0] * shape[1])
        nearest = np.where(n > 0, total / np.maximum(n, 1), np.inf).astype(np.float32).reshape(shape)
        nearest = cv2.erode(nearest, np.ones((2 * steps + 1, 2 * steps + 1), np.uint8),
                            borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
        allowed &= r >= nearest[ij[:, 0], ij[:, 1]] - near_tol
    occupied = np.zeros(shape, np.uint8)
    occupied[ij[allowed, 0], ij[allowed, 1]] = 1
    seed_cells = np.zeros(shape, np.uint8)
    seed_cells[ij[sub_face, 0], ij[sub_face, 1]] = 1
    body = seed_cells
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(steps):  # geodesic dilation: one cell per step, through occupied cells only
        grown = (cv2.dilate(body, kernel) & occupied) | seed_cells
        if np.array_equal(grown, body):
            break
        body = grown
    out = face.copy()
    out[near] = (body[ij[:, 0], ij[:, 1]].astype(bool) & allowed) | face[near]
    return out

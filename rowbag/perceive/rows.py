"""Row detection (thesis 5.2.1): one point cloud → the two lane borders and the obstacle points.

    reduce (metres, rover frame, crop + voxels, outliers, empty check)
    → grid (occupancy, shadowing from the sensor, morphology, contours)
    → borders (contours → left/right clusters → lane-facing points)
    → lines (width tracking eq. 5.1, weighted fits, one side eq. 5.2/5.3, margin eq. 5.4,
      lane eq. 5.5/5.6, misalignment) → obstacles.

Frame-to-frame memory is the explicit ``RowState``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from rowbag.config import RowsConfig
from rowbag.errors import ConfigError, InputError
from rowbag.perceive import borders, grid, level, lines, low_obstacles, obstacles, reduce, vegetation
from rowbag.perceive.border_memory import BorderMemory
from rowbag.perceive.depth import depth_to_points
from rowbag.perceive.tracking import LEFT, RIGHT, Motion, RowTrack, TrackNoise, through_footprint
from rowbag.types import CameraIntrinsics, DepthImage, Line, ObstacleView, RowDebug, RowResult, RowStatus

_OUTLIER_METHODS = ("lattice", "open3d")
VIEW_POINTS = 8000  # band points sampled for the obstacle view (~7 per 10 cm cell of the band box)
_LANES = ("middle", "right", "left")


@dataclass
class RowState:
    """Everything row detection carries from one frame to the next."""

    width: float  # tracked row width ŵ (eq. 5.1)
    memory: borders.SideMemory = field(default_factory=borders.SideMemory)
    track: RowTrack | None = None  # rows.tracking: the tracked lines (None: the thesis' pipeline)
    border_memory: BorderMemory | None = None  # rows.track_border_memory_behind > 0: border points out of view


class _Clock:
    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.ms[name] = (now - self._t) * 1e3
        self._t = now


@dataclass
class ReducedCloud:
    """One cloud after steps 1-6 (``RowDetector.reduce_cloud``): small and picklable."""

    index: np.ndarray  # (M,) int64 linear voxel index of the kept voxels (reduce.Voxels)
    xy: np.ndarray  # (M, 2) float32 their centroids in the rover frame
    n_reference: int  # step 4: voxels of the whole cloud (0: no finite point)
    n_input: int  # points handed in
    kept_points: np.ndarray | None = None  # (M, 3) float32 x, y, z when asked for (debug)
    step_ms: dict[str, float] = field(default_factory=dict)  # wall time of the steps done
    low_band: np.ndarray | None = None  # (K, 3) float32 points under min_height (low_obstacles)
    # input seg: the whole cloud's kept voxels, for the obstacles (None: the same as index / xy)
    all_index: np.ndarray | None = None
    all_xy: np.ndarray | None = None


def _checked_cloud(xyz_sensor: np.ndarray) -> np.ndarray:
    xyz = np.asarray(xyz_sensor)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise InputError(f"row detection needs an (N, 3) point array, got shape {xyz.shape}")
    return xyz


def _checked_transform(sensor_to_base: np.ndarray) -> np.ndarray:
    t = np.asarray(sensor_to_base, dtype=np.float64)
    if t.shape != (4, 4) or not np.isfinite(t).all():
        raise InputError("row detection needs a finite 4x4 sensor-to-base transform")
    return t


class RowDetector:
    """Stateful row detector; ``detect`` once per cloud, ``reset`` between rows or bags."""

    def __init__(self, cfg: RowsConfig | None = None, cloud_scale: float = 1.0) -> None:
        self.cfg = cfg if cfg is not None else RowsConfig()
        if self.cfg.outlier_method not in _OUTLIER_METHODS:
            raise ConfigError(f"config key 'rows.outlier_method' must be one of {list(_OUTLIER_METHODS)}")
        if self.cfg.lane not in _LANES:
            raise ConfigError(f"config key 'rows.lane' must be one of {list(_LANES)}")
        vegetation.check_config(self.cfg)
        self.segmenter = (vegetation.OnnxSegmenter(self.cfg.seg_model, tuple(self.cfg.seg_input_size), self.cfg.seg_crop_class)
                          if self.cfg.input_seg == "onnx" else None)
        self.cloud_scale = float(cloud_scale)
        try:
            self.box = reduce.VoxelBox.from_config(self.cfg)
        except ValueError as exc:
            raise ConfigError(f"config section 'rows': {exc}") from None
        self.band = low_obstacles.Band.from_config(self.cfg, self.box.origin, self.box.resolution, reduce.VOXEL_OFFSET)
        self.weights = lines.Weights(self.cfg.weight_range, self.cfg.weight_width)
        # rows.tracking: off keeps the thesis' two-contour rule (left and right by their y)
        self.pair_rule = (borders.PairRule(self.cfg.max_line_angle_deg, self.cfg.footprint_half_length,
                                           self.cfg.footprint_half_width) if self.cfg.tracking == "on" else None)
        self.state = self._new_state()
        self.last_step_ms: dict[str, float] = {}  # per-step wall time of the last call

    def _new_state(self) -> RowState:
        c = self.cfg
        if c.tracking != "on":
            return RowState(width=c.width_init)
        noise = TrackNoise(
            heading_per_m=c.track_heading_per_m, heading_per_s=c.track_heading_per_s,
            offset_per_m=c.track_offset_per_m, width_per_m=c.track_width_per_m,
            delta_per_m=c.track_delta_per_m, curvature_per_m=c.track_curvature_per_m,
            command_factor=c.track_command_factor, fit_inflation=c.track_fit_inflation,
            min_angle_sigma=math.radians(c.track_min_angle_sigma_deg), min_offset_sigma=c.track_min_offset_sigma,
            delta_sigma=math.radians(c.track_delta_sigma_deg), width_sigma=c.track_width_sigma,
            curvature_sigma=c.track_curvature_sigma,
        )
        memory = BorderMemory(c.track_border_memory_behind, c.voxel_size) if c.track_border_memory_behind > 0 else None
        return RowState(width=c.width_init, track=RowTrack(noise, c.width_init, c.track_gate, c.track_keep_width, c.track_direction_hold_m), border_memory=memory)

    def reset(self) -> None:
        self.state = self._new_state()

    def _reset_track(self) -> None:
        """The track ends (coasted too long, or the rows end behind): its points go with it."""
        assert self.state.track is not None
        self.state.track.reset()
        if self.state.border_memory is not None:
            self.state.border_memory.reset()
        # the side memory's lines were the ended track's: stale once it no longer updates them
        self.state.memory = borders.SideMemory(self.state.memory.last_side)

    # ------------------------------------------------------------------------------ inputs
    def detect_depth(
        self,
        depth: DepthImage,
        intr: CameraIntrinsics,
        cam_to_base: np.ndarray,
        stride: int = 1,
        debug: bool = False,
        rgb: np.ndarray | None = None,
        motion: Motion | None = None,
    ) -> RowResult:
        """Same as ``detect`` on the cloud reconstructed from a depth image (thesis 3.4); ``rgb``:
        the aligned (H, W, 3) colour image, for ``rows.input_seg``."""
        if rgb is None or self.cfg.input_seg == "off":
            return self.detect(depth_to_points(depth, intr, stride=stride), cam_to_base, depth.stamp, debug=debug,
                               motion=motion)
        crop = self.segmenter.mask(rgb) if self.segmenter is not None else vegetation.exg_mask(
            rgb, self.cfg.exg_threshold, self.cfg.exg_min_brightness)
        valid = np.isfinite(depth.depth_m)[::stride, ::stride]
        xyz = depth_to_points(depth, intr, stride=stride)  # the valid pixels in row-major order
        return self.detect(xyz, cam_to_base, depth.stamp, debug=debug, crop=crop[::stride, ::stride][valid],
                           motion=motion)

    def detect(
        self, xyz_sensor: np.ndarray, sensor_to_base: np.ndarray, stamp: float, debug: bool = False,
        rgb: np.ndarray | None = None, crop: np.ndarray | None = None, motion: Motion | None = None,
        attitude: tuple[float, float] | None = None,
    ) -> RowResult:
        """Borders, lane lines and obstacles of one cloud given in the sensor frame. ``rgb``
        (N, 3) uint8 per point or ``crop`` (N,) bool: the crop points for ``rows.input_seg``;
        ``motion``: the rover's motion since the previous call (row tracking carries its lines
        with it); ``attitude``: the rover's (roll, pitch), rad, to level the crop voxels
        (``rowbag.perceive.level``; None: base_link is taken as level)."""
        xyz, t = _checked_cloud(xyz_sensor), _checked_transform(sensor_to_base)
        clock = _Clock()
        reduced = self._reduce_cloud(xyz, t, clock, debug, self._crop_points(xyz, rgb, crop))
        return self._finish(reduced, t, float(stamp), clock, debug, motion, attitude)

    def reduce_cloud(self, xyz_sensor: np.ndarray, sensor_to_base: np.ndarray, debug: bool = False,
                     rgb: np.ndarray | None = None, crop: np.ndarray | None = None) -> ReducedCloud:
        """The stateless first part of ``detect`` (steps 1-6): no ``RowState`` is read or written,
        so another process may compute it ahead; ``detect_reduced`` does the rest."""
        clock = _Clock()
        xyz = _checked_cloud(xyz_sensor)
        return self._reduce_cloud(xyz, _checked_transform(sensor_to_base), clock, debug, self._crop_points(xyz, rgb, crop))

    def _crop_points(self, xyz: np.ndarray, rgb: np.ndarray | None, crop: np.ndarray | None) -> np.ndarray | None:
        """Input seg: the (N,) crop mask of the points, or None (every point feeds the rows)."""
        if self.cfg.input_seg == "off":
            return None
        if crop is None and rgb is not None and self.cfg.input_seg == "exg":
            crop = vegetation.exg_mask(rgb, self.cfg.exg_threshold, self.cfg.exg_min_brightness)
        if crop is None:  # no colour (LIDAR), or onnx without an image: the plain detector
            return None
        crop = np.asarray(crop, bool).reshape(-1)
        if crop.shape[0] != xyz.shape[0]:
            raise InputError(f"input seg: {crop.shape[0]} mask values for {xyz.shape[0]} points")
        return crop

    def detect_reduced(
        self, reduced: ReducedCloud, sensor_to_base: np.ndarray, stamp: float, debug: bool = False,
        motion: Motion | None = None, attitude: tuple[float, float] | None = None,
    ) -> RowResult:
        """``detect`` from the output of ``reduce_cloud`` (same ``sensor_to_base``): identical result."""
        clock = _Clock()
        clock.ms.update(reduced.step_ms)
        return self._finish(reduced, _checked_transform(sensor_to_base), float(stamp), clock, debug, motion, attitude)

    def _finish(self, reduced: ReducedCloud, t: np.ndarray, stamp: float, clock: _Clock, debug: bool,
                motion: Motion | None = None, attitude: tuple[float, float] | None = None) -> RowResult:
        track = self.state.track
        if track is not None:
            if motion is None:  # motion unknown: only the time since the last frame
                dt = stamp - track.last_stamp if track.last_stamp is not None else 0.0
                motion = Motion(0.0, 0.0, 0.0, max(dt, 0.0), False)
            track.predict(motion)
            track.last_stamp = stamp
            if self.state.border_memory is not None:
                self.state.border_memory.move(motion)
            if track.active and track.coast_s > self.cfg.track_max_coast_s + 1e-9:
                self._reset_track()
        result = self._detect(reduced, t, stamp, clock, debug, attitude)
        self.last_step_ms = clock.ms
        if result.debug is not None:
            result.debug.step_ms = dict(clock.ms)
        return result

    # ------------------------------------------------------------------------------ pipeline
    def _detect(self, reduced: ReducedCloud, t: np.ndarray, stamp: float, clock: _Clock, debug: bool,
                attitude: tuple[float, float] | None = None) -> RowResult:
        cfg, box, width = self.cfg, self.box, self.state.width
        dbg = RowDebug(grid_origin=(box.origin[0], box.origin[1]), grid_resolution=box.resolution) if debug else None
        if dbg is not None and reduced.kept_points is not None:
            dbg.kept_points = reduced.kept_points
        if reduced.n_input == 0:  # nothing in front of the sensor: an empty row (issue 4)
            return RowResult(stamp, RowStatus.EMPTY, width=width, debug=dbg)
        index, xy, n_reference = reduced.index, reduced.xy, reduced.n_reference
        if n_reference == 0:  # no finite point
            return RowResult(stamp, RowStatus.EMPTY, width=width, debug=dbg)
        if reduce.is_empty(index.size, n_reference, cfg):
            result = RowResult(stamp, RowStatus.EMPTY, width=width, n_points=int(index.size), debug=dbg)
        else:
            crop = self._crop_mask(index) & ~self._in_footprint(xy)
            if cfg.crop_column_min_top > 0.0 and cfg.tracking == "on":  # off: the thesis' pipeline
                crop &= self._near_high_column(index)
            c_index, c_xy = index[crop], np.compress(crop, xy, axis=0)
            if attitude is not None and cfg.level_with_attitude:  # canopy walls lean with the rover
                c_index, c_xy = level.project_voxels(c_index, c_xy, box, level.gravity_shear(*attitude))
            left_pts, right_pts = self._borders(c_index, c_xy, (float(t[0, 3]), float(t[1, 3])), clock, dbg)
            if self.state.track is None:
                result = self._lines(stamp, left_pts, right_pts, int(index.size), dbg)
            else:
                result = self._tracked_lines(stamp, left_pts, right_pts, int(index.size), dbg)
            clock.lap("lines")
        in_lane: Callable[[np.ndarray], np.ndarray] | None = None
        if result.status.usable and result.left is not None and result.right is not None:
            o_left, o_right = self._obstacle_lines(result.left, result.right)
            kappa, margin = self._curvature(), cfg.obstacle_margin

            def in_lane(p: np.ndarray) -> np.ndarray:
                return obstacles.inside_lane_mask(p, o_left, o_right, margin, kappa, cfg.lane_chord)

        def in_path(p: np.ndarray) -> np.ndarray:
            return obstacles.in_path_mask(p, cfg.path_guard_reach, cfg.path_guard_half_width)

        guard = cfg.path_guard_reach > 0.0
        if in_lane is not None or guard:
            lane_test = in_lane

            def inside(p: np.ndarray) -> np.ndarray:  # where the low-band test looks: lane and/or path
                lane = lane_test(p) if lane_test is not None else np.zeros(p.shape[0], bool)
                return lane | in_path(p) if guard else lane

            points = self._obstacle_points(reduced, index, xy, t, inside, in_lane, result)
            if in_lane is not None:
                result.obstacles = obstacles.lane_obstacles(points, o_left, o_right, margin, cfg.max_obstacles, kappa,
                                                            cfg.lane_chord)
            if guard:
                on_path = np.compress(in_path(points), points, axis=0)
                result.path_obstacles = obstacles.thin_nearest(on_path, cfg.max_obstacles).astype(np.float32)
        clock.lap("obstacles")
        return result

    def _obstacle_points(self, reduced: ReducedCloud, index: np.ndarray, xy: np.ndarray, t: np.ndarray,
                         inside: Callable[[np.ndarray], np.ndarray], in_lane: Callable[[np.ndarray], np.ndarray] | None,
                         result: RowResult) -> np.ndarray:
        """Solid voxels (and, with ``obstacle_low``, the low band's bodies where ``inside``) ahead of
        ``obstacle_min_x`` and off the footprint, (M, 2) base_link; input seg: from the whole cloud.
        With lane lines (``in_lane``), ``result.view`` is set from the low band (the obstacle
        memory's free evidence)."""
        cfg, box = self.cfg, self.box
        o_index = index if reduced.all_index is None else reduced.all_index
        o_xy = xy if reduced.all_xy is None else reduced.all_xy
        if cfg.obstacle_low:  # the band below obstacle_solid_min_height takes the low-band test
            above = self._crop_mask(o_index, cfg.obstacle_solid_min_height)
            o_index, o_xy = o_index[above], np.compress(above, o_xy, axis=0)
        solid = obstacles.obstacle_voxels(o_index, box.shape, box.resolution, cfg.obstacle_min_extent,
                                          cfg.obstacle_min_rise, cfg.obstacle_open)
        # np.compress / np.take for rows of (N, 2) arrays: the same rows, ~10x faster than a[mask] / a[idx]
        points = np.compress(solid, o_xy, axis=0)
        if reduced.low_band is not None and reduced.low_band.shape[0]:
            h = low_obstacles.heights(reduced.low_band, cfg)
            low = low_obstacles.low_obstacles(reduced.low_band, h, t[:3, 3], cfg, inside)
            points = np.concatenate([points, low]) if low.shape[0] else points
            if h is not None and in_lane is not None:
                result.view = self._view(reduced.low_band, h, in_lane)
        # ahead of the rover only (it does not reverse in a row), and not its own body
        return np.compress((points[:, 0] >= cfg.obstacle_min_x) & ~self._in_footprint(points), points, axis=0)

    def _reduce_cloud(self, xyz: np.ndarray, t: np.ndarray, clock: _Clock, debug: bool,
                      crop: np.ndarray | None = None) -> ReducedCloud:
        """Steps 1-6 of the first list: kept voxel indices, their (x, y), reference count (``ReducedCloud``).
        ``crop``: input seg, the points the rows are built from (the obstacles take every point)."""
        cfg, box = self.cfg, self.box
        if xyz.shape[0] == 0:
            return ReducedCloud(np.zeros(0, np.int64), np.zeros((0, 2), np.float32), 0, 0)
        q = reduce.voxel_units(xyz, t, self.cloud_scale, box)
        if crop is not None:
            whole = self._reduce_cloud(xyz, t, clock, debug)
            step_ms = dict(clock.ms)
            rows = reduce.voxelise(xyz[crop], t, self.cloud_scale, box, footprint=cfg.empty_reference == "footprint",
                                   with_z=debug or cfg.outlier_method == "open3d",
                                   units=q[crop])
            keep = self._inliers(rows)
            clock.lap("input_seg")
            clock.ms = {**step_ms, "input_seg": clock.ms["input_seg"]}
            return ReducedCloud(rows.index[keep], np.compress(keep, rows.xy, axis=0), rows.n_reference, xyz.shape[0],
                                whole.kept_points, dict(clock.ms), whole.low_band, whole.index, whole.xy)
        vox = reduce.voxelise(xyz, t, self.cloud_scale, box, with_z=debug or cfg.outlier_method == "open3d", units=q,
                              footprint=cfg.empty_reference == "footprint")
        clock.lap("voxel_crop")
        band = low_obstacles.band_points(q, self.band, cfg.obstacle_low_max_points) if cfg.obstacle_low else None
        clock.lap("low_band")
        if vox.index.size == 0:
            return ReducedCloud(vox.index, vox.xy, vox.n_reference, xyz.shape[0], step_ms=dict(clock.ms), low_band=band)
        keep = self._inliers(vox)
        clock.lap("outliers")
        kept = np.column_stack([vox.xy[keep], vox.z[keep]]).astype(np.float32) if debug and vox.z is not None else None
        return ReducedCloud(vox.index[keep], np.compress(keep, vox.xy, axis=0), vox.n_reference, xyz.shape[0], kept,
                            dict(clock.ms), band)

    def _obstacle_lines(self, left: Line, right: Line) -> tuple[Line, Line]:
        """The borders that obstacle points must lie ``obstacle_margin`` inside of: with row
        tracking, moved in by the part of ``obstacle_border_sigmas`` x each border's scatter that
        exceeds that margin (the canopy's rough edge is no obstacle)."""
        track, cfg = self.state.track, self.cfg
        if track is None:
            return left, right
        extra = {k: max(cfg.obstacle_border_sigmas * s - cfg.obstacle_margin, 0.0) for k, s in track.edge_sigma.items()}
        return lines.shifted(left, -extra.get(LEFT, 0.0)), lines.shifted(right, extra.get(RIGHT, 0.0))

    def _curvature(self) -> float:
        """Curvature of the tracked row (0 without tracking or a track)."""
        track = self.state.track
        return track.curvature if track is not None and track.active else 0.0

    def _view(self, band: np.ndarray, h: np.ndarray, in_lane: Callable[[np.ndarray], np.ndarray]) -> ObstacleView:
        """Where the low-obstacle test looked this frame, on ``obstacle_view_cell`` cells of the
        band box whose centres lie inside the obstacle lines (``in_lane``: ``obstacles.inside_lane_mask``), ahead of ``obstacle_min_x`` and
        outside the footprint: ``seen``, a band point there (ground or body); ``free``, the
        ground seen there (below ``obstacle_free_max_z``) and, unless
        ``obstacle_free_with_standing``, nothing above ``obstacle_ground_clearance`` (``h``:
        heights above the local ground)."""
        cfg = self.cfg
        cell = cfg.obstacle_view_cell
        x0, y0 = max(cfg.min_x, 0.0), -cfg.obstacle_low_lateral
        nx = int(math.ceil((cfg.obstacle_low_reach - x0) / cell))
        ny = int(math.ceil(2 * cfg.obstacle_low_lateral / cell))
        k = max(1, band.shape[0] // VIEW_POINTS)  # a regular sample: many points per cell remain
        band, h = band[::k], h[::k]
        flat = np.minimum(np.maximum(((band[:, 0] - x0) / cell).astype(np.intp), 0), nx - 1)
        flat *= ny
        flat += np.minimum(np.maximum(((band[:, 1] - y0) / cell).astype(np.intp), 0), ny - 1)
        above = h >= cfg.obstacle_ground_clearance
        # cells hit, as bool scatters (the same cells as np.bincount(...) > 0, cheaper)
        seen = np.zeros(nx * ny, bool)
        seen[flat] = True
        ground = np.zeros(nx * ny, bool)
        ground[flat[~above & (band[:, 2] <= cfg.obstacle_free_max_z)]] = True
        if cfg.obstacle_free_with_standing:
            free = ground
        else:
            standing = np.zeros(nx * ny, bool)
            standing[flat[above]] = True
            free = ground & ~standing
        # only cells the obstacle test covers (their centres)
        idx = np.flatnonzero(seen)
        centres = np.column_stack([x0 + (idx // ny + 0.5) * cell, y0 + (idx % ny + 0.5) * cell])
        out = (centres[:, 0] >= cfg.obstacle_min_x) & ~self._in_footprint(centres)
        out[out] = in_lane(np.compress(out, centres, axis=0))
        seen[idx[~out]] = False
        free &= seen
        return ObstacleView(x0, y0, cell, seen.reshape(nx, ny), free.reshape(nx, ny))

    def _in_footprint(self, xy: np.ndarray) -> np.ndarray:
        """Voxels inside the rover's footprint: the rover's own body (a mast LIDAR sees it)."""
        hl, hw = self.cfg.footprint_half_length, self.cfg.footprint_half_width
        return (np.abs(xy[:, 0]) < hl) & (np.abs(xy[:, 1]) < hw)

    def _inliers(self, vox: reduce.Voxels) -> np.ndarray:
        """Step 6: statistical outlier removal, a keep-mask of the voxels."""
        cfg = self.cfg
        if cfg.outlier_method == "open3d":
            return reduce.open3d_inliers(np.column_stack([vox.xy, vox.z]), cfg.outlier_neighbors, cfg.outlier_std_ratio)
        return reduce.lattice_inliers(vox.index, self.box, cfg.outlier_std_ratio)

    def _crop_mask(self, index: np.ndarray, min_z: float | None = None) -> np.ndarray:
        """Voxels at or above ``rows.crop_min_height`` (voxel centre; or ``min_z``): the crop rows;
        the lower band (grass, boxes) only feeds the obstacles."""
        box = self.box
        iz = index % box.shape[2]
        z = box.origin[2] + (iz + 0.5) * box.resolution
        return z >= (self.cfg.crop_min_height if min_z is None else min_z)

    def _near_high_column(self, index: np.ndarray) -> np.ndarray:
        """Voxels whose grid cell lies within ``rows.crop_column_reach`` of a cell holding a voxel
        ``crop_column_min_top`` high: grass reaching into the crop band (to ~0.7 m) has none, a
        canopy or a trunk has; a canopy's lowest leaves may stand out beyond the foliage above."""
        box, cfg = self.box, self.cfg
        cell = index // box.shape[2]
        high = np.zeros((box.shape[0], box.shape[1]), np.uint8)
        high.ravel()[cell[self._crop_mask(index, cfg.crop_column_min_top)]] = 1
        reach = int(round(cfg.crop_column_reach / box.resolution))
        if reach > 0:
            high = cv2.dilate(high, np.ones((2 * reach + 1, 2 * reach + 1), np.uint8))
        return high.ravel()[cell] != 0

    def _borders(
        self, index: np.ndarray, xy: np.ndarray, sensor_xy: tuple[float, float], clock: _Clock, dbg: RowDebug | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Second list: grid, shadowing, morphology, contours, sides, lane-facing border points."""
        cfg, box = self.cfg, self.box
        lit = grid.shadow(grid.occupancy_grid(index, box.shape), box.origin[:2], box.resolution, sensor_xy)
        clock.lap("shadow")
        filtered = grid.morphology(lit.grid, cfg.morph_close, cfg.morph_open)
        outlines, labels = grid.contours(filtered)
        clock.lap("contours")
        cell = index // box.shape[2]
        row = cell // box.shape[1]
        sides = borders.assign_sides(
            xy, row, labels.ravel()[cell], outlines, lit, sensor_xy, self.state.memory,
            cfg.hole_min_gap, cfg.hole_run_fraction, cfg.min_border_points, self.pair_rule,
        )
        left_pts = np.take(xy, borders.facing_border(xy, row, sides.left, borders.LEFT), axis=0)
        right_pts = np.take(xy, borders.facing_border(xy, row, sides.right, borders.RIGHT), axis=0)
        clock.lap("borders")
        if dbg is not None:
            res, (x0, y0) = box.resolution, dbg.grid_origin
            dbg.grid = filtered
            dbg.contours = [np.column_stack([x0 + (c[:, 0] + 0.5) * res, y0 + (c[:, 1] + 0.5) * res]) for c in outlines]
            dbg.left_border, dbg.right_border = left_pts, right_pts
        return left_pts, right_pts

    def _lines(
        self, stamp: float, left_pts: np.ndarray, right_pts: np.ndarray, n_kept: int, dbg: RowDebug | None
    ) -> RowResult:
        cfg, st = self.cfg, self.state
        # "greater than a given threshold" (seed); facing borders hold one point per grid row,
        # so their points are unique
        has_l = left_pts.shape[0] > cfg.min_border_points
        has_r = right_pts.shape[0] > cfg.min_border_points
        if has_l and has_r:
            med = lines.median_width(left_pts, right_pts, self.weights)
            if med < cfg.min_width:
                return RowResult(stamp, RowStatus.TOO_NARROW, width=st.width, n_points=n_kept, debug=dbg)
            st.width = lines.update_width(st.width, med, cfg.width_gain)
            left, right = lines.fit_pair(left_pts, right_pts, st.width, self.weights, cfg.fit_iterations,
                                         cfg.parallel_spread_deg, cfg.short_border_x_std)
            side, status = borders.BOTH, RowStatus.OK
        elif has_r:
            right = lines.fit_single(right_pts, self.weights)
            left = lines.left_from_right(right, st.width)
            side, status = borders.RIGHT, RowStatus.ONE_SIDE
        elif has_l:
            left = lines.fit_single(left_pts, self.weights)
            right = lines.right_from_left(left, st.width)
            side, status = borders.LEFT, RowStatus.ONE_SIDE
        else:
            return RowResult(stamp, RowStatus.NO_DATA, width=st.width, n_points=n_kept, debug=dbg)

        if lines.is_misaligned(left, cfg.max_line_angle_deg) or lines.is_misaligned(right, cfg.max_line_angle_deg):
            return RowResult(stamp, RowStatus.MISALIGNED, left=left, right=right, width=st.width,
                             n_points=n_kept, debug=dbg)
        st.memory = borders.SideMemory(side, left, right)
        lane_left, lane_right = lines.choose_lane(*lines.with_margin(left, right, cfg.safety_margin), cfg.lane)
        reach = max(float(p[:, 0].max()) for p, used in ((left_pts, has_l), (right_pts, has_r)) if used)
        return RowResult(stamp, status, left=left, right=right, lane_left=lane_left, lane_right=lane_right,
                         width=st.width, n_points=n_kept, debug=dbg, reach=reach)

    def _across_the_row(self, fits: dict[str, lines.BorderFit], direction: float | None) -> list[str]:
        """The sides whose fit is steeper than max_line_angle_deg while the row direction of a
        track (rad, rover frame; None: none) runs within that angle of the heading: one canopy,
        or trees lined up across the rows, not the row (rows.track_direction_hold_m)."""
        cfg = self.cfg
        if direction is None or cfg.track_direction_hold_m <= 0.0 or (
                abs(math.remainder(direction, math.pi)) > math.radians(cfg.max_line_angle_deg)):
            return []
        return [k for k, f in fits.items() if lines.is_misaligned(f.line, cfg.max_line_angle_deg)]

    def _border_fit(self, side: str, pts: np.ndarray, track: RowTrack | None) -> tuple[lines.BorderFit | None, str, bool]:
        """The robust fit of one border's points (started from the line the track predicts for
        them), or None and why it is no row line; the flag: it is a row line that ends behind
        the rover."""
        cfg = self.cfg
        if pts.shape[0] <= cfg.min_border_points:
            return None, "", False
        x, y = pts[:, 0], pts[:, 1]
        w = self.weights.of(x, y)
        start = track.predicted_fit(side, lines.curve_gains(x, w)) if track is not None else None
        fit = lines.robust_fit(x, y, w, cfg.fit_scale_floor, start=start)
        if fit.sigma > cfg.max_border_sigma and start is not None:
            # two structures in one border's points (its canopy, and the next row through a gap):
            # the median scale spans both; seek the one nearest the tracked line instead
            near = lines.robust_fit(x, y, w, cfg.fit_scale_floor, start=start, scale=cfg.max_border_sigma)
            if near.sigma <= cfg.max_border_sigma:
                fit = near
        if fit.inliers < cfg.min_inlier_fraction:
            return None, f"{side}: not a line ({fit.inliers:.0%} inliers)", False
        span = fit.x_hi - fit.x_lo
        if fit.sigma > cfg.max_border_sigma:
            return None, f"{side}: not a line ({fit.sigma:.2f} m scatter)", False
        if fit.x_hi < cfg.min_border_ahead:
            return None, f"{side}: behind the rover", True
        if span < cfg.min_border_length:
            return None, f"{side}: too short ({span:.2f} m)", False
        if fit.n_inliers * cfg.voxel_size / (span + cfg.voxel_size) < cfg.min_border_coverage:
            return None, f"{side}: too sparse ({fit.n_inliers} points over {span:.1f} m)", False
        if through_footprint(fit.line, side, cfg.footprint_half_length, cfg.footprint_half_width):
            return None, f"{side}: through the rover's footprint", False
        return fit, "", False

    def _tracked_lines(
        self, stamp: float, left_pts: np.ndarray, right_pts: np.ndarray, n_kept: int, dbg: RowDebug | None
    ) -> RowResult:
        """Robust fits of the borders, plausibility checks, gating against the tracked lines and
        the track's update (rows.tracking: on)."""
        cfg, st = self.cfg, self.state
        track, memory = st.track, st.border_memory
        assert track is not None
        fits: dict[str, lines.BorderFit] = {}
        reasons: list[str] = []
        behind = 0
        for side, pts in ((LEFT, left_pts), (RIGHT, right_pts)):
            if memory is not None:
                pts = memory.with_remembered(side, pts, cfg.min_border_points)
            fit, why, ends_behind = self._border_fit(side, pts, track if track.active else None)
            if fit is not None:
                fits[side] = fit
            elif why:
                reasons.append(why)
                behind += ends_behind
        if fits and not track.active:  # the track that ended, its direction turned with the motion since
            for side in self._across_the_row(fits, track.lost_direction):
                reasons.append(f"{side}: across the row the last track followed")
                del fits[side]
        if not fits and behind and behind == len(reasons):  # the rows end behind the rover: nothing ahead
            self._reset_track()
            return RowResult(stamp, RowStatus.EMPTY, width=track.width, n_points=n_kept, debug=dbg,
                             reason="; ".join(reasons))
        if not track.active:
            if not fits:
                status = RowStatus.NO_ROW if reasons else RowStatus.NO_DATA
                return RowResult(stamp, status, width=track.width, n_points=n_kept, debug=dbg,
                                 reason="; ".join(reasons))
            track.start(fits)
            accepted = dict.fromkeys(fits, True)
        else:
            upd = track.update(fits)
            accepted = upd.accepted
            reasons += [f"{k}: off the tracked line ({math.sqrt(d):.1f} sigma)" for k, d in upd.mahalanobis.items()
                        if not accepted[k]]
            stale = [k for k in fits if not accepted[k] and cfg.track_restart_border_m > 0
                     and track.gated_out_for(k) >= cfg.track_restart_border_m]
            if fits and not any(accepted.values()) and track.rejected_frames >= cfg.track_reinit_frames:
                across = self._across_the_row(fits, float(track.s[0]))
                if len(across) < len(fits):  # the measurements have disagreed with the track for too long
                    fits = {k: f for k, f in fits.items() if k not in across}
                    track.start(fits)
                    accepted = dict.fromkeys(fits, True)
                    reasons.append("new track")
                    if memory is not None:  # points kept along the old track are not this one's
                        memory.reset()
            elif stale and any(accepted.values()) and track.restart_border(stale[0], fits[stale[0]]):
                # one border gated out frame after frame while the other keeps the track, and its
                # fit parallel to that one: the angle between the borders or the width locked
                # onto a wrong pair of early fits
                accepted[stale[0]] = True
                reasons.append(f"{stale[0]} border restarted (gated out over {cfg.track_restart_border_m:g} m)")
        if memory is not None:
            memory.commit(accepted, fits)
        n_acc = sum(accepted.values())
        status = RowStatus.OK if n_acc == 2 else RowStatus.ONE_SIDE if n_acc == 1 else RowStatus.PREDICTED
        if status == RowStatus.PREDICTED:
            reasons.append(f"predicted for {track.coast_s:.1f} s")
        hl, hw = cfg.footprint_half_length, cfg.footprint_half_width
        clear = track.keep_clear(hl, hw, cfg.lane_chord)
        left, right = track.lines(cfg.lane_chord)
        if not clear or through_footprint(left, LEFT, hl, hw) or through_footprint(right, RIGHT, hl, hw):
            # a tracked border deep inside the rover: only a wrong track puts one there (e.g. a
            # neighbouring row taken for the only border seen, the other placed at the width)
            width = track.width
            self._reset_track()
            reasons.append("tracked lines through the rover's footprint")
            return RowResult(stamp, RowStatus.NO_ROW, width=width, n_points=n_kept, debug=dbg,
                             reason="; ".join(reasons))
        st.width = track.width
        s_dir, s_off = track.sigmas()
        conf = math.exp(-0.5 * ((s_dir / math.radians(cfg.confidence_angle_deg)) ** 2
                                + (s_off / cfg.confidence_offset) ** 2))
        low = conf < cfg.min_confidence
        low_dir = math.exp(-0.5 * (s_dir / math.radians(cfg.confidence_angle_deg)) ** 2) < cfg.min_confidence
        if low:
            reasons.append("low confidence")
        common = dict(width=st.width, n_points=n_kept, debug=dbg, confidence=conf, reason="; ".join(reasons),
                      low_confidence=low, low_direction_confidence=low_dir)
        if st.width < cfg.min_width:
            return RowResult(stamp, RowStatus.TOO_NARROW, left=left, right=right, **common)
        if lines.is_misaligned(left, cfg.max_line_angle_deg) or lines.is_misaligned(right, cfg.max_line_angle_deg):
            return RowResult(stamp, RowStatus.MISALIGNED, left=left, right=right, **common)
        side = borders.BOTH if n_acc == 2 else (LEFT if accepted.get(LEFT) else RIGHT if accepted.get(RIGHT) else None)
        st.memory = borders.SideMemory(side if side is not None else st.memory.last_side, left, right)
        lane_left, lane_right = lines.choose_lane(*lines.with_margin(left, right, cfg.safety_margin), cfg.lane)
        reach = max((fits[k].x_hi for k in fits if accepted[k]), default=math.nan)
        return RowResult(stamp, status, left=left, right=right, lane_left=lane_left, lane_right=lane_right,
                         reach=reach, **common)


__all__ = ["ReducedCloud", "RowDetector", "RowState"]

"""Every parameter of rowbag, with the thesis' defaults, in one place.

``Config()`` is the default configuration. ``load_config(path)`` reads a YAML file holding any
subset of the sections below (unknown keys are rejected with the dotted key named), and
``Config.to_yaml()`` dumps the full configuration (``rowbag config``). ``config_schema()``
generates ``schemas/config.schema.json`` (a test checks the committed file is up to date).

Where the thesis (seed, chapter 5/6) gives a number it is used and cited; elsewhere the value is
our choice: a one-line comment on the field, the reasons and measurements in docs/defaults.md
(RowsConfig still keeps them on its fields). Every key's help: rowbag/config_help.py.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from rowbag.config_ranges import RANGES, check_ranges, interval
from rowbag.errors import ConfigError


@dataclass
class TopicsConfig:
    """Topic overrides; empty means auto-detect from message types (rowbag.io.roles)."""

    cloud: str = ""
    rgb: str = ""
    depth: str = ""
    camera_info: str = ""
    gps: str = ""
    odom: str = ""
    cmd_vel: str = ""
    start: str = ""  # std_msgs/Empty or Bool topic that starts the mission (thesis 5.4)
    cancel: str = ""  # topic that cancels the mission


@dataclass
class FramesConfig:
    base_frame: str = "base_link"
    # m; fallback sensor position in base_link when the bag has no /tf_static for it (docs/defaults.md)
    sensor_translation: list[float] = field(default_factory=lambda: [0.3, 0.0, 0.5])
    sensor_rpy: list[float] = field(default_factory=lambda: [-1.5707963267948966, 0.0, -1.5707963267948966])
    cloud_scale: float = 1.0  # thesis 5.2.1 step 1: multiply cloud coordinates to get metres
    # s; a header stamp farther than this from its message's log time is not trusted and the
    # frame is put on its log time (rowbag.io.stamps: also stamps of 0 and stamps running backwards)
    max_stamp_offset: float = 5.0


@dataclass
class RowsConfig:
    """Row detection from a point cloud (thesis 5.2.1)."""

    voxel_size: float = 0.05  # m; thesis: "a specified resolution (e.g., 5 cm)"; also grid cell
    max_range: float = 5.0  # m; crop points farther than this (x) — camera depth loses precision
    max_lateral: float = 4.0  # m; crop |y| beyond this (neighbouring rows)
    min_height: float = 0.45  # Points lower than this above the ground are dropped (ground, traversable grass) (docs/defaults.md)
    crop_min_height: float = 0.55  # Only voxels at least this high are crop (grid, borders, width); lower ones are obstacles only (docs/defaults.md)
    max_height: float = 1.80  # m; "sky" crop — keeps the pergola canopy out of the grid
    crop_column_min_top: float = 0.0  # m; with row tracking, a crop voxel counts only where its grid cell holds a voxel this high (tall grass is not a row; 0 = off, e.g. 0.8 in tall grass) (docs/defaults.md)
    crop_column_reach: float = 0.2  # m; cells within this distance of such a column count too (a canopy's lowest leaves stand out beyond those above) (docs/defaults.md)
    # project the crop voxels along gravity onto the base plane with the odometry's roll / pitch (docs/defaults.md)
    level_with_attitude: bool = True
    level_max_tilt_deg: float = 20.0  # deg; a larger roll / pitch is taken for a bad orientation: not levelled, counted
    min_x: float = -1.0  # Points behind this x are ignored (negative: behind the sensor too, as 360-degree LIDARs see the row) (docs/defaults.md)
    outlier_neighbors: int = 16  # statistical outlier removal: neighbours considered (open3d)
    outlier_std_ratio: float = 2.0  # ... and the std multiplier
    outlier_method: str = "lattice"  # Outlier filter: "lattice" (neighbour count on the voxel lattice) or "open3d" (docs/defaults.md)
    empty_fraction: float = 0.05  # thesis step 7: row is empty below this fraction of step 4
    empty_reference: str = "footprint"  # Reference of the empty-row test: voxels over the crop box's (x, y) extent ("footprint") or of the whole cloud ("cloud", the thesis) (docs/defaults.md)
    min_points: int = 30  # also empty below this absolute count
    morph_close: int = 3  # closing kernel (cells) to fill gaps between foliage
    morph_open: int = 1  # opening kernel (cells) to remove isolated noise; 1 = off
    hole_min_gap: float = 0.4  # m; a gap in a single contour's y-profile this wide splits it
    hole_run_fraction: float = 0.9  # angular bins seeing >= this x the deepest range form the hole
    min_border_points: int = 5  # thesis: "greater than a given threshold, e.g., 5" unique points
    min_width: float = 0.8  # m; "row too narrow" below this median width
    width_init: float = 2.5  # m; initial row-width estimate (Riseholme ≈ 2.5 m)
    width_gain: float = 0.1  # K in eq. 5.1
    weight_range: float = 0.3  # Weight of a border point by its range in the line fit (docs/defaults.md)
    weight_width: float = 200.0  # 1/m^2; 5 cm off the width costs as much as 1.7 m of range
    fit_iterations: int = 2  # re-weighting passes of the width term
    parallel_spread_deg: float = 5.0  # Borders differing more in direction than this are refitted as parallel (docs/defaults.md)
    short_border_x_std: float = 0.35  # m; 0 = never refit (the thesis' independent fits)
    tracking: str = "on"  # "on": robust border fits, plausibility checks and gating against lines tracked over frames; "off": the thesis' per-frame fits (docs/defaults.md)
    fit_scale_floor: float = 0.04  # m; smallest residual scale of the robust border fit
    min_inlier_fraction: float = 0.5  # a border fit explaining less (weighted) is not a row line
    min_border_length: float = 0.3  # m; nor is one whose inliers span less along x,
    min_border_coverage: float = 0.1  # cover less of that span (inlier grid rows x voxel / span; bare trees ~0.15),
    max_border_sigma: float = 0.25  # m; or scatter more about it (robust residual scale);
    min_border_ahead: float = 0.3  # m; points behind support a border, but it must reach this far ahead
    lane_chord: float = 1.6  # m; tracked curved rows reach the NMPC as their chord over [0, this] (its reach)
    footprint_half_length: float = 0.30  # m; the rover's footprint (|x|, |y|), which no border
    footprint_half_width: float = 0.25  # m; may cross; points inside it are the rover's own
    obstacle_min_x: float = 0.0  # m; obstacle points only ahead of this (rows use points from min_x)
    # m; every frame, lines or not: solid points this far straight ahead stop a coast or the fallback (0: off) (docs/defaults.md)
    path_guard_reach: float = 2.0
    path_guard_half_width: float = 0.35  # m; ... within this of the rover's axis (R of eq. 5.12)
    obstacle_border_sigmas: float = 2.0  # Row tracking: points within this many robust sigmas of a border are its canopy edge, not obstacles (docs/defaults.md)
    track_gate: float = 13.8  # squared Mahalanobis distance of a border fit (chi2, 2 dof, 99.9 %)
    track_max_coast_s: float = 1.0  # s; lines predicted this long without an accepted border
    track_reinit_frames: int = 8  # frames in a row with every border gated out: start a new track
    track_direction_hold_m: float = 5.0  # m; a track running ahead is not replaced by a fit steeper than max_line_angle_deg (this long after it ended; 0: off) (docs/defaults.md)
    track_restart_border_m: float = 1.5  # m driven with one border gated out in each frame it was measured (the other kept): restart it (0 = off)
    track_heading_per_m: float = 0.02  # rad/sqrt(m); row-direction random walk along the row
    track_heading_per_s: float = 0.03  # rad/s; yaw that odometry misses
    track_offset_per_m: float = 0.03  # m/sqrt(m); lateral offset random walk
    track_width_per_m: float = 0.01  # m/sqrt(m); the row width changes slowly
    track_delta_per_m: float = 0.005  # rad/sqrt(m); non-parallel borders build up over metres
    track_curvature_per_m: float = 0.003  # 1/m per sqrt(m); row curvature changes over tens of metres
    track_command_factor: float = 3.0  # motion noise x this when only the command is known
    track_fit_inflation: float = 8.0  # border-fit variance x this: canopy roughness correlates over ~0.4 m = 8 cells
    track_min_angle_sigma_deg: float = 0.5  # deg; floor of a border fit's angle sigma
    track_min_offset_sigma: float = 0.02  # m; floor of a border fit's offset sigma
    track_delta_sigma_deg: float = 1.0  # deg; prior: the two borders of a row are near parallel
    track_width_sigma: float = 0.5  # m; prior sigma of the width at the start of a track
    track_keep_width: bool = True  # A new track starts from the width an earlier one measured, not width_init (docs/defaults.md)
    track_curvature_sigma: float = 0.005  # 1/m; prior sigma of the curvature at the start of a track
    # m; border points that left the sensor's view are kept (odometry) until this far behind base_link; 0: off (docs/defaults.md)
    track_border_memory_behind: float = 0.5
    confidence_angle_deg: float = 3.0  # Row-direction sigma at which the confidence falls to exp(-1/2) (docs/defaults.md)
    confidence_offset: float = 0.10  # m
    min_confidence: float = 0.5
    safety_margin: float = 0.30  # R_m in eq. 5.4 (m)
    lane: str = "middle"  # "middle" | "right" | "left" (eq. 5.5 / 5.6)
    max_line_angle_deg: float = 55.0  # misaligned when a border is steeper than this from x
    max_obstacles: int = 50  # bound on obstacle points handed to the NMPC
    obstacle_margin: float = 0.05  # m; occupied points this far inside the lane lines are obstacles
    obstacle_min_extent: float = 0.30  # Wide bodies (boxes, people) are obstacles (docs/defaults.md)
    obstacle_min_rise: float = 0.30  # m; tall bodies (posts, trunks edge-on) are obstacles
    obstacle_open: int = 1  # Obstacle cells must survive an opening with a square of this size (1 = off) (docs/defaults.md)
    obstacle_low: bool = True  # Look for obstacles below min_height too, by surface continuity (false: the thesis' single threshold) (docs/defaults.md)
    obstacle_low_reach: float = 4.5  # m; x extent of the low band in front of the rover
    obstacle_low_lateral: float = 1.2  # m; |y| extent of the low band
    obstacle_low_floor: float = -0.6  # m; bottom of the band in base_link (slopes, a pitched rover)
    obstacle_low_max_points: int = 80000  # Clouds with more points are scanned for the low band with a stride (0 = every point) (docs/defaults.md)
    obstacle_ground_tile: float = 0.30  # m; tile of the local ground estimate
    obstacle_ground_step: float = 0.08  # m; a tile this much above a neighbour is a body's top
    obstacle_ground_clearance: float = 0.06  # m above the local ground: candidate points
    obstacle_ground_blind_grade: float = 0.08  # Ground in the blind zone by the footprint: at most base_link z = 0 + this per m ahead (< 0 = off) (docs/defaults.md)
    obstacle_face_bin_deg: float = 0.25  # Azimuth / elevation bin of the sensor view for face continuity (docs/defaults.md)
    obstacle_face_max_gap: int = 2  # empty bins a run may bridge (cameras sparser than the bins)
    obstacle_face_step: float = 0.04  # m; neighbouring fronts of one face differ by less than this
    obstacle_face_step_per_m: float = 0.01  # m per m of range added to it (depth noise)
    obstacle_face_step_per_m2: float = 0.0  # ... plus this per square metre of range (stereo depth noise) (docs/defaults.md)
    obstacle_face_noise_scale: float = 0.2  # This times the ground's range-squared scatter (range_noise) is added to the stereo term (0 = off) (docs/defaults.md)
    obstacle_face_smooth_rows: int = 5  # With range-growing noise: far fronts take the median over this many elevation bins up and down (0 = off) (docs/defaults.md)
    obstacle_face_noise_max: float = 0.006  # m/m^2; cap on that scatter coefficient (grass on a camera's ground)
    obstacle_face_project: bool = True  # With range-growing noise: a face's points are reported at its smoothed range, not their own noisy one (docs/defaults.md)
    obstacle_occluder_both_sides: bool = True  # With range-growing noise: an occluder is nearer than the fronts on both sides, so a body's near corner is kept (docs/defaults.md)
    obstacle_min_face_width: float = 0.12  # m; a face at least this wide across the view is solid
    obstacle_min_body_height: float = 0.10  # m above the ground the face must reach (docs/defaults.md)
    obstacle_face_min_bins: int = 4  # ... and hold at least this many bins with a return
    obstacle_face_roughness: float = 0.015  # m; mean |step| between its fronts at most this
    obstacle_face_roughness_per_m: float = 0.006  # m per m of range added to it
    obstacle_face_jump: float = 0.03  # m; a link of a face stepping more than this is a jump (+ stereo noise)
    obstacle_face_max_jumps: float = 0.4  # Largest fraction of a face's links that may jump (grass: blade to blade), frames without range-growing noise (LIDARs) (docs/defaults.md)
    obstacle_face_max_jumps_noisy: float = 1.0  # The same for frames with range-growing noise (stereo cameras); 1 = off (docs/defaults.md)
    obstacle_face_max_see_through: float = 0.0  # Largest fraction of a face's inner bins through which farther points show (weeds; 1 = off) (docs/defaults.md)
    obstacle_see_through_margin: float = 0.05  # m per m of range beyond the front (+ the step tolerance) a point must lie to show through
    obstacle_body_grow: float = 0.15  # m; solid faces extended to connected candidates this far: the whole body, not one face run (docs/defaults.md)
    obstacle_body_grow_cell: float = 0.05  # m; cell of that growth (candidates connect through cells that hold one)
    obstacle_body_grow_range: float = 3.0  # m from the sensor; only faces this near grow (the NMPC reaches ~2.1 m; far stereo faces are spread by noise)
    obstacle_view_cell: float = 0.10  # m; cell of the grid of places the low-obstacle test saw (negative evidence)
    obstacle_free_with_standing: bool = True  # A place whose ground is seen is free even with points above it (grass) unless they are obstacles
    obstacle_free_max_z: float = 0.08  # m above base_link; ground seen higher gives no negative evidence (a body's top)
    obstacle_solid_min_height: float = 0.75  # Voxels at least this high take the solidity test; lower ones the low-band test (docs/defaults.md)
    input_seg: str = "off"  # Input Seg: rows from crop points only ("exg" excess-green, "onnx" a model), obstacles from the whole cloud (docs/defaults.md)
    exg_threshold: float = 0.08  # (2G - R - B) / (R + G + B) above this is crop
    exg_min_brightness: float = 60.0  # R + G + B below this (shadow, sensor black) is not crop
    seg_model: str = ""  # path of the ONNX model (input_seg "onnx")
    seg_input_size: list[int] = field(default_factory=lambda: [320, 240])  # model input width, height
    seg_crop_class: int = 1  # class id of the crop in the model's output


@dataclass
class NmpcConfig:
    """NMPC (thesis 5.2.2). The thesis does not give horizon or weights; ours are documented."""

    horizon: int = 20  # steps; prediction horizon T_H (docs/defaults.md)
    dt: float = 0.2  # s per prediction step (the controller itself runs at the frame rate)
    v_max: float = 0.4  # m/s; thesis 6.3 sets v_max = 0.4 in simulation
    v_min: float = 0.0  # m/s; no reversing inside a row (the fallback controller may reverse)
    w_max: float = 1.0  # rad/s; skid-steer rovers of this size turn ~1 rad/s in place
    k_lane: float = 1.0  # weight K_lane of the distance to the lane centre (docs/defaults.md)
    k_orientation: float = 1.0  # K_orientation, eq. 5.16
    k_lin: float = 1.0  # K_lin, diagonal of R in eq. 5.13 (per (m/s)^2 of change per step)
    k_ang: float = 2.0  # K_ang, diagonal of R (per (rad/s)^2 of change per step)
    k_travel: float = 10.0  # K_travel, eq. 5.15 (per metre travelled along the mid line)
    # weight of the heading cap (a steep cost beyond heading_cap from the lane direction) (docs/defaults.md)
    k_heading: float = 1.0
    heading_cap: float = 0.45  # rad
    obstacle_radius: float = 0.35  # R in eq. 5.12 (m) about base_link: must cover the body (Jackal corners 0.333 m) plus clearance
    obstacle_memory_cell: float = 0.05  # m; cell size of the obstacle memory in the odometry frame (docs/defaults.md)
    # frames; an obstacle point is used once seen in this many consecutive frames in view (docs/defaults.md)
    obstacle_memory_min_views: int = 2
    # frames; a remembered point is forgotten after its place is seen free this many times (0: never) (docs/defaults.md)
    obstacle_memory_forget_after: int = 3
    # m; obstacle points are remembered up to this range (NMPC reach ~2.1 m; a VLP-16 sees a 0.20 m
    # box only from ~2.1 m on; 4.5 remembered grass faces far ahead) (docs/defaults.md)
    obstacle_memory_range: float = 3.0
    guard_radius: float = 0.30  # m; radius of the straight-ahead guard against remembered points (docs/defaults.md)
    slack_weight: float = 1000.0  # cost per m² of obstacle-constraint violation (docs/defaults.md)
    max_obstacles: int = 50  # candidate obstacle points per solve, most relevant first
    obstacles_per_step: int = 8  # points; obstacle constraints per prediction step after screening (docs/defaults.md)
    max_resolves: int = 2  # re-selections per solve when the check above finds a violation
    # multi-start when the plan travels less than this fraction of v_max T_H (docs/defaults.md)
    detour_trigger: float = 0.5
    detour_turn_rate: float = 0.8  # rad/s, largest turn rate of the detour guess
    detour_margin: float = 0.1  # m beyond R at which the detour guess passes the outermost point
    # frames; frames a "slow" multi-start trigger is skipped after the warm start won (docs/defaults.md)
    detour_cooldown: int = 3
    time_budget: float = 0.0  # s; per-frame wall-time budget for extra starts (docs/defaults.md)
    max_iter: int = 60  # solver iteration cap per solve (best iterate used, status max_iter)
    max_cpu_time: float = 0.0  # s; CPU time per solve (IPOPT only) (docs/defaults.md)
    tol: float = 1e-6  # solver tolerance (IPOPT tol / fatrop tolerance)
    warm_start: bool = True  # start from the previous solution shifted by one step
    failure_mode: str = "decay"  # "stop" | "decay": command after a failed solve
    decay: float = 0.5  # factor applied to the previous command per failed solve
    solver: str = "fatrop"  # NLP solver: "fatrop" or "ipopt" (docs/defaults.md)
    # solver for a second round when the best result failed or needs slack (docs/defaults.md)
    backup_solver: str = "ipopt"


@dataclass
class FallbackConfig:
    """Fallback controller (thesis 5.1): back to the last good lane centre, then re-align."""

    k_lin: float = 0.8  # 1/s; v = k_lin * distance: 0.25 m off → 0.2 m/s (saturates beyond)
    k_ang: float = 1.5  # 1/s; w = k_ang * heading error: 0.4 rad → 0.6 rad/s (saturates)
    v_max: float = 0.2  # m/s; half the NMPC speed: the rover may be reversing blind
    w_max: float = 0.6  # rad/s
    position_tolerance: float = 0.10  # m; phase 1 (move to the lane centre) done within this
    yaw_tolerance: float = 0.10  # rad; phase 2 (rotate to the row direction) done within this
    # Heading error above which phase 1 turns on the spot before driving (no wide arcs into vines).
    turn_in_place: float = 0.6  # rad
    timeout: float = 20.0  # s; fallback gives up (mission failure) after this


@dataclass
class TargetsConfig:
    """Target detection (thesis 5.3): HSV colour filter + DBSCAN on the masked depth."""

    # OpenCV HSV (H 0-179). Default: the simulator's orange fruit boxes.
    hsv_lower: list[int] = field(default_factory=lambda: [5, 150, 120])
    hsv_upper: list[int] = field(default_factory=lambda: [22, 255, 255])
    min_pixels: int = 60  # px; target-coloured pixels needed for a detection (docs/defaults.md)
    max_depth: float = 4.0  # m
    voxel_size: float = 0.03
    dbscan_eps: float = 0.10
    dbscan_min_points: int = 10
    min_cluster_points: int = 20
    match_distance: float = 0.6  # m; a detection within this of a known target is that target
    match_volume_ratio: float = 4.0  # ... and with bounding-box volumes within this ratio
    # m; box sides are floored to this for the volume test (a face seen head-on has no depth) (docs/defaults.md)
    min_box_side: float = 0.2
    # px; clusters this close to the image border are cut off and ignored (docs/defaults.md)
    border_margin_px: float = 2.0
    max_pose_age: float = 0.2  # s; odometry must bracket the image stamp within this
    # m; an occluder is this much nearer than the box (above the depth noise at 4 m) (docs/defaults.md)
    occlusion_margin: float = 0.10
    occluder_min_height: float = 0.08  # m; above ground undulation between the box and the occluder
    occlusion_ring_px: int = 2
    occlusion_min_pixels: int = 3  # isolated noisy depth pixels do not occlude
    # s; time constant with which a target's past views lose weight (odometry drift) (docs/defaults.md)
    view_memory_s: float = 3.0


@dataclass
class MissionConfig:
    """Behaviour tree and target approach (thesis 5.3, 5.4)."""

    pause_s: float = 3.0  # pause beside a reached target
    reach_offset: float = 0.0  # m; reached when x_rover >= x_target + reach_offset (row frame)
    # m; distance travelled without any row in view that ends the row (docs/defaults.md)
    end_of_row_distance: float = 2.5
    end_of_row_time: float = 8.0  # s without a row in view → end of row (2.5 m at 0.4 m/s + margin)
    # m; when the rows drop out short of the farthest row point seen, both limits above stretch
    # until the rover is this far past it (< 0: off) (docs/defaults.md)
    end_of_row_past_reach: float = 1.0
    start_on_topic: bool = False  # wait for the start topic even when the bag has none
    # What the mission does with tracked lines below rows.min_confidence: "slow" drives the NMPC on
    # them at most low_confidence_v, "coast" as if measured, "fallback" treats them as unusable
    low_confidence: str = "slow"
    low_confidence_v: float = 0.2  # m/s
    # s; "slow": low-confidence lines are driven this long after the last confident ones (< 0: no limit) (docs/defaults.md)
    low_confidence_max_s: float = 10.0
    # s; rows misaligned / too narrow this long hands over to the fallback (docs/defaults.md)
    fallback_after_s: float = 0.2
    # deg; rover yaw this far from the row direction triggers the fallback (docs/defaults.md)
    max_heading_error_deg: float = 75.0
    # deg; the NMPC resumes once the yaw error is below this (docs/defaults.md)
    resume_heading_error_deg: float = 30.0
    # s; after the fallback manoeuvre, wait this long for usable rows before failing (docs/defaults.md)
    recovery_wait_s: float = 5.0
    # m; targets farther than this across the row are tracked but not approached (docs/defaults.md)
    target_max_lateral: float = 2.0
    row_heading_tau: float = 2.0  # s; time constant of the row-direction average (docs/defaults.md)
    # deg; lane lines differing more in direction than this do not update the row heading (docs/defaults.md)
    row_heading_max_spread_deg: float = 5.0
    # rad/s; lane lines turning faster than this do not update the row heading (docs/defaults.md)
    row_heading_max_rate: float = 0.05
    # deg; lane lines farther than this from the row heading do not become the fallback goal (docs/defaults.md)
    goal_max_heading_error_deg: float = 20.0
    # m; a target this close along the row to one already reached is the same stop (docs/defaults.md)
    same_stop_distance: float = 0.3
    coast_k_heading: float = 1.0  # 1/s; heading gain while coasting without rows (docs/defaults.md)
    coast_w_max: float = 0.3  # rad/s; the NMPC's typical in-row yaw rates, far below w_max
    coast_max_heading_error_deg: float = 20.0  # deg; beyond this the rover turns before moving on
    # s; standing still this long (row navigation or target approach) in front of an obstacle
    # starts a recovery (<= 0: off) (docs/defaults.md)
    blocked_after_s: float = 5.0
    blocked_speed: float = 0.02  # m/s; |v| below this counts as standing still
    blocked_recoveries: int = 1  # fallbacks for a standstill before the mission fails
    blocked_backoff: float = 1.0  # m; distance backed off before a recovery (docs/defaults.md)
    blocked_clear_distance: float = 2.0  # m; distance from the block that ends the recovery pass (docs/defaults.md)
    # m; coasting stops for a remembered obstacle this close ahead on the path (docs/defaults.md)
    coast_stop_distance: float = 0.5


@dataclass
class EvaluateConfig:
    """Metrics from the GPS track (thesis 6.2, 6.4) and commanded-vs-actual statistics."""

    lane: str = "center"  # "center" | "right" | "left"; desired path (thesis 6.4, eq. 5.5/5.6)
    # m; free border-to-border width for right/left lanes (0 = rows.width_init) (docs/defaults.md)
    row_width: float = 0.0
    min_fix_status: int = 0  # reject fixes with status below this (-1 no fix)
    min_speed: float = 0.05  # m/s; clearance starts/ends when the rover moves faster than this
    speed_span: float = 1.0  # s; chord over which the GPS speed is taken without odometry (docs/defaults.md)
    heading_step: float = 0.5  # m along the row over which the GPS heading is taken (fix noise)
    max_lag: float = 2.0  # s; largest command→motion delay searched by cross-correlation
    max_align_gap: float = 0.5  # s; recorded cmd/odometry older than this is "missing" at a frame
    max_fix_sigma: float = 0.0  # m; reject fixes reporting a horizontal std above this (canopy, 6.4); 0 = keep
    lag_min_correlation: float = 0.5  # a lag is reported only where the cross-correlation peak reaches this
    max_row_distance: float = 20.0  # m; a row that no fix comes this close to is an input error
    min_pass_length: float = 10.0  # m; shorter stretches through a row gap are not passes
    vine_smoothing: float = 3.0  # m; bandwidth of the smooth row line through the surveyed vines
    vine_step: float = 0.5  # m; vertex spacing of the vine-row and gap polylines
    gap_tolerance: float = 1.0  # m; track-fitted passes this close across the rows share a gap


@dataclass
class BaselineConfig:
    """Peer baseline "SegMin" (thesis 2.2.2, ref. [10]): depth-histogram proportional controller.

    Not the thesis' controller: used only by ``rowbag bench`` as the comparison. The CNN crop
    mask of [10] is replaced by a depth + height (+ optional HSV greenness) mask, since no
    segmentation weights are available offline.
    """

    max_depth: float = 3.5  # m; a pixel closer than this (camera z) is a near obstacle (docs/defaults.md)
    min_depth: float = 0.2  # m; closer pixels are sensor artefacts
    min_height: float = 0.45  # m above base_link ground; lower pixels are ground or tall grass, not crop
    use_color: bool = False  # also require the HSV "greenness" range below (CNN-mask stand-in)
    hsv_lower: list[int] = field(default_factory=lambda: [30, 40, 20])  # OpenCV HSV, green foliage
    hsv_upper: list[int] = field(default_factory=lambda: [95, 255, 255])
    stride: int = 2  # pixel subsampling of the depth image before masking
    smooth_sigma: float = 0.03  # Gaussian smoothing of the column histogram, fraction of width
    # columns within this fraction of (max - min) above the minimum count as minimal (docs/defaults.md)
    min_tolerance: float = 0.05
    min_mask_fraction: float = 0.01  # fewer mask pixels than this fraction → no crops seen
    v_max: float = 0.4  # m/s; same limit as the NMPC in the thesis' simulations (6.3)
    w_max: float = 1.0  # rad/s
    k_v: float = 1.0  # v = v_max * (1 - k_v * e^2), e = normalised column offset in [-1, 1]
    k_w: float = 4.0  # w = -k_w * sign(e) * e^2 (quadratic law of [10])
    empty_action: str = "stop"  # "stop" | "straight": command when no crops are seen
    # s; drive straight on at v_max this long after crops were last seen (docs/defaults.md)
    empty_grace_s: float = 6.0


@dataclass
class SimConfig:
    """Simulator (``rowbag simulate``). Our choices; sensor numbers from the seed's tables 6.3/6.4.

    The CLI flags (--world, --sensor, --rover, --targets, ...) choose the scenario; these fields
    hold the physical parameters behind it.
    """

    # --- world
    origin_lat: float = 44.9  # deg; geo-origin of the synthetic worlds (a Piedmont vineyard)
    origin_lon: float = 8.2  # deg
    origin_alt: float = 200.0  # m
    rows: int = 4  # vine rows of the synthetic worlds (lanes = rows - 1)
    row_spacing: float = 2.5  # m; straight/curved (Riseholme ≈ 2.5 m, thesis 6.4 real ≈ 2-2.5 m)
    pergola_row_spacing: float = 4.0  # m; thesis 6.4: pergola intra-row space ≈ 4 m
    row_length: float = 20.0  # m
    curve_radius: float = 30.0  # m; radius of the middle lane of the curved world
    vine_spacing: float = 1.4  # m (Riseholme ≈ 1.4 m)
    pole_every: int = 5  # a pole every this many vines, and at both row ends
    foliage_bottom: float = 0.55  # m; lowest leaves above the ground
    foliage_top: float = 1.7  # m; mean canopy top
    foliage_top_variation: float = 0.25  # m; amplitude of the smooth canopy-height variation
    foliage_thickness: float = 0.45  # m; mean wall thickness across the row
    foliage_cell: float = 0.2  # m; size of one leaf clump
    foliage_density: float = 0.75  # mean probability that a clump is present
    gap_rate: float = 0.04  # gaps (missing plants) per metre of row
    gap_length: float = 0.9  # m; mean gap length
    pergola_height: float = 2.1  # m; height of the closed overhead canopy
    terrain_roughness: float = 0.03  # m; amplitude of ground undulation (gives pitch/roll)
    ground_cross_slope_deg: float = 0.0  # deg; the field slopes up to the left of the rows
    ground_grade_deg: float = 0.0  # deg; ... and up along them
    canopy_edge_roughness: float = 0.06  # m; std of the clumps' offset across the row (real canopy ~0.15)
    stray_branches: float = 0.0  # per metre of row: thin branches reaching 0.2-0.7 m into the lane
    orchard_tree_spacing: float = 2.0  # m between the bare trees of the orchard world
    orchard_row_spacing: float = 4.0  # m between its rows
    grass_patches: float = 0.15  # tall-grass patches per metre of lane
    grass_height: float = 0.35  # m; mean blade height
    # --- RGB-D camera (mount on base_link)
    camera_xyz: list[float] = field(default_factory=lambda: [0.25, 0.0, 0.45])  # m
    camera_pitch: float = 0.17  # rad, nose down (≈ 10 deg)
    camera_width: int = 640  # px of the undecimated aligned colour/depth stream (16:9)
    camera_height: int = 360
    camera_rate: float = 15.0  # Hz
    depth_noise: float = 0.01  # depth std as a fraction of range at the model's reference range
    depth_dropout: float = 0.02  # fraction of invalid pixels at the reference range (grows with range)
    # --- VLP-16
    lidar_xyz: list[float] = field(default_factory=lambda: [0.1, 0.0, 0.75])  # m, on a Husky mast
    lidar_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # deg; mount roll, pitch, yaw
    lidar_rate: float = 10.0  # Hz
    lidar_azimuth_res: float = 0.2  # deg (VLP-16 at 10 Hz)
    lidar_noise: float = 0.015  # m range std (datasheet ±3 cm)
    lidar_max_range: float = 100.0  # m
    # --- GPS
    gps_rate: float = 5.0  # Hz
    gps_xyz: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.8])  # antenna on base_link
    gps_sigma_open: float = 0.015  # m horizontal std, RTK fix in the open
    gps_sigma_degraded: float = 0.6  # m std when the sky is mostly blocked
    gps_blocked_threshold: float = 0.45  # sky fraction blocked above which the fix degrades
    gps_jump_rate: float = 0.08  # biased jumps per second while degraded
    gps_jump_size: float = 1.5  # m; std of one jump of the bias
    gps_bias_tau: float = 8.0  # s; the bias decays back with this time constant
    gps_dropout: float = 0.15  # probability of a missing fix per degraded sample
    # --- odometry
    odom_rate: float = 50.0  # Hz
    odom_scale_error: float = 0.02  # std of the wheel-radius scale error (constant per run)
    odom_gyro_bias: float = 0.004  # rad/s std of the initial yaw-rate bias (gives curved drift)
    odom_gyro_walk: float = 0.0005  # rad/s/sqrt(s) bias random walk
    odom_attitude: bool = True  # the odometry orientation carries roll / pitch (an IMU fused in, as robot_localization in 3-D)
    odom_attitude_bias_deg: float = 0.3  # deg; std of the constant roll / pitch error per run (IMU mounting, levelling)
    odom_attitude_noise_deg: float = 0.1  # deg; std of the roll / pitch noise per message
    # --- rover and driver
    physics_rate: float = 100.0  # Hz
    control_rate: float = 10.0  # Hz of the driver's commands (cmd_vel)
    slip_sigma: float = 0.03  # relative std of wheel-slip noise on v and w
    speed: float = 0.4  # m/s; scripted driver cruise speed (thesis 6.3 v_max)
    speed_noise: float = 0.03  # m/s std of the scripted speed
    lookahead: float = 1.0  # m; pure-pursuit look-ahead distance
    offset_amplitude: float = 0.15  # m; deliberate lateral offsets of the scripted driver
    offset_period: float = 12.0  # s
    start_backoff: float = 1.5  # m before the row start where the rover is placed
    start_lateral: float = 0.0  # m left of the lane centre where the rover starts (real runs start off it)
    start_yaw_deg: float = 0.0  # deg; start heading left of the lane direction
    epoch: float = 1700000000.0  # s; simulated time of the first message (fixed: deterministic)


@dataclass
class ReplayConfig:
    """``rowbag replay`` execution (not in the thesis): how, never what, is computed; the
    outputs are byte-identical for every value."""

    pipeline: str = "auto"  # pipelined replay: "auto" | "on" | "off" (docs/defaults.md)
    pipeline_min_mb: float = 150.0  # MB of (uncompressed) chunk data for "auto" (benchmarks/replay.py)
    pipeline_min_idle_cpus: float = 1.5  # idle CPUs (over 0.1 s at the start) for "auto"; 0: no check
    workers: int = 2  # prefetch worker processes, each reading whole chunks (0: the serial replay)
    prefetch_chunks: int = 3  # chunks in flight per worker (bounds memory: window x chunk results)
    worker_nice: int = 5  # niceness added to the prefetch workers (docs/defaults.md)
    # NMPC NLPs compiled to C, cached per machine: "auto" | "on" | "off" (docs/defaults.md)
    nmpc_compile: str = "auto"
    nmpc_compile_min_frames: int = 600  # frames of a bag for "auto" to start compiling missing NLPs


@dataclass
class ExecutorConfig:
    """How replay / evaluate / regress spread their bags (one task per bag) over processes or a
    Ray cluster; never what is computed (not part of the config hash)."""

    kind: str = "local"  # local: a process pool on this machine (no Ray import); ray: Ray Core tasks
    ray_address: str = ""  # Ray cluster to join ("HEAD_IP:6379"); empty: a local Ray instance for the run
    max_retries: int = 2  # re-runs of a bag whose worker process died (killed, node lost); bag errors are not retried
    cpus_per_bag: float = 1.0  # CPUs reserved per bag task (one replay is one process)
    # Ray memory reserved per bag task, MB: base + per GB of bag (a replay's peak RSS is flat in
    # the bag's length, ~250-300 MB; large chunks add buffers). Capped at the largest node's memory.
    memory_base_mb: float = 512.0
    memory_per_gb_mb: float = 128.0


@dataclass
class Config:
    topics: TopicsConfig = field(default_factory=TopicsConfig)
    frames: FramesConfig = field(default_factory=FramesConfig)
    rows: RowsConfig = field(default_factory=RowsConfig)
    nmpc: NmpcConfig = field(default_factory=NmpcConfig)
    fallback: FallbackConfig = field(default_factory=FallbackConfig)
    targets: TargetsConfig = field(default_factory=TargetsConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    sim: SimConfig = field(default_factory=SimConfig)  # rowbag simulate
    baseline: BaselineConfig = field(default_factory=BaselineConfig)  # rowbag bench peer baseline
    replay: ReplayConfig = field(default_factory=ReplayConfig)  # rowbag replay execution (outputs unaffected)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)  # where the bags run (outputs unaffected)

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)

    def hash(self) -> str:
        """Stable short hash of the configuration that shapes results (for reports and
        regression): every section but ``replay`` and ``executor``, which only say how it runs."""
        data = self.to_dict()
        data.pop("replay")
        data.pop("executor")
        blob = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> Config:
        return validate(_build(cls, data or {}, ""))

    def replace(self, **sections: dict[str, Any]) -> Config:
        """A copy with some fields changed: ``cfg.replace(nmpc={"v_max": 0.5})``."""
        merged = self.to_dict()
        for name, values in sections.items():
            if name not in merged:
                raise ConfigError(f"unknown configuration section '{name}'")
            merged[name].update(values)
        return Config.from_dict(merged)


def load_config(path: str | Path | None) -> Config:
    """Defaults overlaid with a YAML file (any subset of keys)."""
    if path is None:
        return Config()
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {p}")
    try:
        data = yaml.load(p.read_text(encoding="utf-8"), Loader=_YamlLoader)  # noqa: S506 - a SafeLoader
    except UnicodeDecodeError:
        raise ConfigError(f"config file {p} is not a YAML text file (not UTF-8 text)") from None
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        where = f" (line {line + 1})" if line is not None else ""
        raise ConfigError(f"config file {p} is not valid YAML{where}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {p} must hold a mapping of sections")
    return Config.from_dict(data)


class _YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader, also reading YAML 1.2 floats without a dot (``1e-2``, ``5E3``) as
    numbers: YAML 1.1 makes them strings, and '1e-2' was rejected as "must be a number"."""


_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _build(cls: type, data: Any, prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"config key '{prefix.rstrip('.') or '<root>'}' must be a mapping")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown config key '{prefix}{unknown[0]}' (known: {', '.join(fields)})"
        )
    kwargs = {}
    for name, value in data.items():
        hint = hints[name]
        key = prefix + name
        if dataclasses.is_dataclass(hint):
            kwargs[name] = _build(hint, value, key + ".")
            continue
        kwargs[name] = _coerce(hint, value, key)
        default = fields[name].default_factory() if fields[name].default_factory is not dataclasses.MISSING else fields[name].default
        # Every list parameter is a fixed-size vector (xyz, rpy, HSV): keep the default's length.
        if isinstance(default, list) and len(kwargs[name]) != len(default):
            raise ConfigError(f"config key '{key}' must have {len(default)} values, got {len(kwargs[name])}")
        # Counts, sizes and iteration caps are never negative (the one signed integer is a status).
        if hint is int and kwargs[name] < _INT_MIN.get(key, 0):
            raise ConfigError(f"config key '{key}' must be >= {_INT_MIN.get(key, 0)}, got {kwargs[name]}")
    return cls(**kwargs)


_INT_MIN = {"evaluate.min_fix_status": -1}


def _coerce(hint: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(hint)
    if origin is list:
        (item,) = typing.get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(f"config key '{key}' must be a list")
        return [_coerce(item, v, f"{key}[{i}]") for i, v in enumerate(value)]
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config key '{key}' must be true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key '{key}' must be an integer")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config key '{key}' must be a number")
        if not math.isfinite(value):
            raise ConfigError(f"config key '{key}' must be a finite number, got {value}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{key}' must be a string")
        return value
    raise ConfigError(f"config key '{key}' has an unsupported type")  # pragma: no cover


_CHOICES = {
    ("rows", "lane"): ["middle", "right", "left"],
    ("nmpc", "failure_mode"): ["stop", "decay"],
    ("nmpc", "solver"): ["fatrop", "ipopt", "sqpmethod"],
    ("evaluate", "lane"): ["center", "right", "left"],
    ("baseline", "empty_action"): ["stop", "straight"],
    ("rows", "outlier_method"): ["lattice", "open3d"],
    ("replay", "pipeline"): ["auto", "on", "off"],
    ("replay", "nmpc_compile"): ["auto", "on", "off"],
    ("rows", "tracking"): ["on", "off"],
    ("rows", "empty_reference"): ["footprint", "cloud"],
    ("mission", "low_confidence"): ["slow", "coast", "fallback"],
    ("executor", "kind"): ["local", "ray"],
}


def validate(cfg: Config) -> Config:
    """Range/choice checks that the type system cannot express."""
    for (section, name), choices in _CHOICES.items():
        value = getattr(getattr(cfg, section), name)
        if value not in choices:
            raise ConfigError(f"config key '{section}.{name}' must be one of {choices}, got '{value}'")
    if cfg.nmpc.backup_solver not in ("", "fatrop", "ipopt"):
        raise ConfigError(f"config key 'nmpc.backup_solver' must be one of ['', 'fatrop', 'ipopt'], got '{cfg.nmpc.backup_solver}'")
    if cfg.executor.cpus_per_bag <= 0:
        raise ConfigError("config key 'executor.cpus_per_bag' must be > 0")
    check_ranges(cfg)  # every numeric range and order, in one table (rowbag.config_ranges)
    return cfg


def config_schema() -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of the YAML configuration."""

    from rowbag.config_help import HELP, describe

    def for_type(hint: Any, default: Any, path: tuple[str, str] | None) -> dict[str, Any]:
        if dataclasses.is_dataclass(hint):
            return for_class(hint)
        origin = typing.get_origin(hint)
        if origin is list:
            (item,) = typing.get_args(hint)
            out: dict[str, Any] = {"type": "array", "items": for_type(item, None, None)}
            if isinstance(default, list):
                out["minItems"] = out["maxItems"] = len(default)
        else:
            out = {
                bool: {"type": "boolean"},
                int: {"type": "integer"},
                float: {"type": "number"},
                str: {"type": "string"},
            }[hint]
        if path in _CHOICES:
            out["enum"] = _CHOICES[path]
        if path is not None and f"{path[0]}.{path[1]}" in RANGES:
            lo, lo_in, hi, hi_in = interval(RANGES[f"{path[0]}.{path[1]}"])
            if math.isfinite(lo):
                out["minimum" if lo_in else "exclusiveMinimum"] = lo
            if math.isfinite(hi):
                out["maximum" if hi_in else "exclusiveMaximum"] = hi
        if default is not None:
            out["default"] = default
        return out

    def for_class(cls: type) -> dict[str, Any]:
        hints = typing.get_type_hints(cls)
        inst = cls()
        props = {}
        for f in dataclasses.fields(cls):
            default = getattr(inst, f.name)
            if dataclasses.is_dataclass(default):
                default = None
            section = {v: k for k, v in _SECTIONS.items()}.get(cls)
            props[f.name] = for_type(hints[f.name], default, (section, f.name) if section else None)
            if section and f"{section}.{f.name}" in HELP:
                props[f.name]["description"] = describe(f"{section}.{f.name}") + f" (source: {HELP[f'{section}.{f.name}'][2]})"
        return {"type": "object", "additionalProperties": False, "properties": props}

    schema = for_class(Config)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "rowbag configuration"
    return schema


_SECTIONS = {f.name: f.type for f in dataclasses.fields(Config)}
_SECTIONS = {name: typing.get_type_hints(Config)[name] for name in _SECTIONS}

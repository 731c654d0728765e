"""Every parameter of rowbag, with the thesis' defaults, in one place.

``Config()`` is the default configuration. ``load_config(path)`` reads a YAML file holding any
subset of the sections below (unknown keys are rejected with the dotted key named), and
``Config.to_yaml()`` dumps the full configuration (``rowbag config``). ``config_schema()``
generates ``schemas/config.schema.json`` (a test checks the committed file is up to date).

Where the thesis (seed, chapter 5/6) gives a number it is used and cited; elsewhere the value is
our choice, documented on the field.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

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
    # Fallback camera/LIDAR -> base_link extrinsics when the bag has no /tf_static for the
    # sensor frame: translation (m) and roll, pitch, yaw (rad) of the sensor in base_link.
    # Default: a camera 0.3 m ahead, 0.5 m up, optical frame (z forward, x right, y down).
    sensor_translation: list[float] = field(default_factory=lambda: [0.3, 0.0, 0.5])
    sensor_rpy: list[float] = field(default_factory=lambda: [-1.5707963267948966, 0.0, -1.5707963267948966])
    cloud_scale: float = 1.0  # thesis 5.2.1 step 1: multiply cloud coordinates to get metres


@dataclass
class RowsConfig:
    """Row detection from a point cloud (thesis 5.2.1)."""

    voxel_size: float = 0.05  # m; thesis: "a specified resolution (e.g., 5 cm)"; also grid cell
    max_range: float = 5.0  # m; crop points farther than this (x) — camera depth loses precision
    max_lateral: float = 4.0  # m; crop |y| beyond this (neighbouring rows)
    # m above base_link ground plane; tolerates a tilted rover. 0.45 rather than the 0.2 that only
    # removes the ground: tall grass (~0.35 m, traversable) above 0.2 m became obstacles in the
    # lane and the NMPC stopped or swerved in front of it (closed loop, rowbag bench). The thesis'
    # own remedy ("a minimum height threshold"); obstacles lower than this are not seen.
    min_height: float = 0.45
    # m; only voxels at least this high are crop (grid, contours, borders, width); the lower ones
    # (from min_height) are obstacles only. Tall grass (~0.35 m) and fruit boxes (0.30 m) in the
    # lane are not rows: with a single band they became border points (lane "too narrow", lines
    # pulled in) and the rover swerved. Vine canopies start at ~0.5 m. Set = min_height for the
    # thesis' single band (low crops).
    crop_min_height: float = 0.45
    max_height: float = 1.80  # m; "sky" crop — keeps the pergola canopy out of the grid
    min_x: float = 0.0  # m; points behind the rover are ignored
    outlier_neighbors: int = 16  # statistical outlier removal: neighbours considered (open3d)
    outlier_std_ratio: float = 2.0  # ... and the std multiplier
    # "lattice": neighbour-count statistic on the voxel lattice (fast, see perceive/reduce.py);
    # "open3d": PointCloud.remove_statistical_outlier (mean k-NN distance, k-d tree per frame)
    outlier_method: str = "lattice"
    empty_fraction: float = 0.05  # thesis step 7: row is empty below this fraction of step 4
    min_points: int = 30  # also empty below this absolute count
    morph_close: int = 3  # closing kernel (cells) to fill gaps between foliage
    morph_open: int = 1  # opening kernel (cells) to remove isolated noise; 1 = off
    hole_min_gap: float = 0.4  # m; a gap in a single contour's y-profile this wide splits it
    hole_run_fraction: float = 0.9  # angular bins seeing >= this x the deepest range form the hole
    min_border_points: int = 5  # thesis: "greater than a given threshold, e.g., 5" unique points
    min_width: float = 0.8  # m; "row too narrow" below this median width
    width_init: float = 2.5  # m; initial row-width estimate (Riseholme ≈ 2.5 m)
    width_gain: float = 0.1  # K in eq. 5.1
    # fit weight 1 / (1 + weight_range * r + weight_width * (w_i - ŵ)^2), r = range from the
    # rover, w_i = distance from the other border: the seed's two penalty terms summed
    weight_range: float = 0.3  # 1/m
    weight_width: float = 200.0  # 1/m^2; 5 cm off the width costs as much as 1.7 m of range
    fit_iterations: int = 2  # re-weighting passes of the width term
    safety_margin: float = 0.30  # R_m in eq. 5.4 (m)
    lane: str = "middle"  # "middle" | "right" | "left" (eq. 5.5 / 5.6)
    max_line_angle_deg: float = 55.0  # misaligned when a border is steeper than this from x
    max_obstacles: int = 50  # bound on obstacle points handed to the NMPC
    obstacle_margin: float = 0.05  # m; occupied points this far inside the lane lines are obstacles
    # Obstacle cells must survive a morphological opening of the occupancy grid with a square of
    # this many cells (1 = off). 2 drops most tall-grass blades (traversable, 1-3 cm) that make
    # the NMPC swerve on camera clouds, but also the one-cell-thin rings a VLP-16 leaves on a box
    # face, so it is off by default; dense grass patches survive it anyway.
    obstacle_open: int = 1


@dataclass
class NmpcConfig:
    """NMPC (thesis 5.2.2). The thesis does not give horizon or weights; ours are documented."""

    # Horizon: 20 x 0.2 s = 4 s ≈ 1.6 m at v_max, inside the ~5 m camera range the lane lines are
    # fitted on. The travel reward is a Meyer term only, so the horizon must reach past an
    # obstacle for passing it to beat stopping in front of it: with 2 s (0.8 m) the closed-loop
    # box test stops at the box, with 4 s it passes. 20 steps keep the NLP small.
    horizon: int = 20  # steps (T_H)
    dt: float = 0.2  # s per prediction step (the controller itself runs at the frame rate)
    v_max: float = 0.4  # m/s; thesis 6.3 sets v_max = 0.4 in simulation
    v_min: float = 0.0  # m/s; no reversing inside a row (the fallback controller may reverse)
    w_max: float = 1.0  # rad/s; skid-steer rovers of this size turn ~1 rad/s in place
    # Weights (our choice; the thesis gives none), tuned in the closed-loop tests
    # (tests/test_nmpc.py): C_lane is 1 on the lane lines and C_align is 1 at 45 deg, so
    # K_lane = K_orientation = 1 per step; K_travel = 10 per metre makes full speed optimal and
    # makes detouring around an obstacle (C_lane ~0.25 for ~10 steps) cheaper than stopping.
    # Closed loop (simulated straight 20 m row, D435, no grass): K_ang 0.5 → 2 takes omega_std
    # from 0.045 to 0.037 rad/s (MAE 0.025 m either way). Raising K_orientation / K_lane to 4 damps
    # more (0.013 m, 0.018 rad/s) but slows convergence from a 0.2 m offset (8 s → ~16 s).
    k_lane: float = 1.0  # K_lane, eq. 5.16
    k_orientation: float = 1.0  # K_orientation, eq. 5.16
    k_lin: float = 1.0  # K_lin, diagonal of R in eq. 5.13 (per (m/s)^2 of change per step)
    k_ang: float = 2.0  # K_ang, diagonal of R (per (rad/s)^2 of change per step)
    k_travel: float = 10.0  # K_travel, eq. 5.15 (per metre travelled along the mid line)
    obstacle_radius: float = 0.35  # R in eq. 5.12 (m): rover half-width plus clearance
    # Eq. 5.12 is softened with one slack s_k >= 0 per step shared by all obstacles
    # (R^2 - d^2 <= s_k), penalised by slack_weight * sum(s_k) (exact L1 penalty): when a point is
    # already within R the problem stays feasible and the solver pushes away from it; otherwise
    # a local solution of the hard-constrained problem is one of the softened problem (the weight
    # exceeds the constraint multipliers); the softened problem also has a spurious local minimum
    # "through" a cluster, which the multi-start below escapes.
    slack_weight: float = 1000.0  # per m^2 of violation
    max_obstacles: int = 50  # candidate obstacle points per solve, most relevant first
    # Constraint screening: eq. 5.12 is imposed at step k for the obstacles_per_step candidates
    # nearest to the expected x_k (warm start), a fixed-size parameter block, so the NLP is built
    # once. The solution is then checked against ALL candidates at every step; if one is
    # violated the set is re-selected around the new trajectory and solved again (max_resolves),
    # so an accepted solution satisfies eq. 5.12 for every point exactly like the full problem
    # (N x M constraints), at a fraction of the cost (benchmarks/nmpc.py).
    # K slots per step. 8 rather than 4: with 4, a plan sliding along a box face leaves the screened
    # window and needs re-solves (fatrop has no dual warm start, so each re-solve costs about as
    # many iterations as the first); 8 halves the frames that re-solve and cuts the tail.
    obstacles_per_step: int = 8
    max_resolves: int = 2  # re-selections per solve when the check above finds a violation
    # Multi-start: if obstacles are in reach and the plan travels less than detour_trigger x
    # v_max T_H (stuck in front of an obstacle), needs slack (drives through a cluster) or the
    # solve failed / hit the cap (and on a cold start whose rollout hits a point), ONE more start
    # is made: of the cheap guesses detour-left / detour-right / stand-still, scored by eq. 5.13
    # of their rollout + slack, the best one of another class than the result; the lower
    # objective wins; then at most one backup-solver start (<= 3 starts per frame). 0 disables it.
    detour_trigger: float = 0.5
    detour_turn_rate: float = 0.8  # rad/s, largest turn rate of the detour guess
    detour_margin: float = 0.1  # m beyond R at which the detour guess passes the outermost point
    # After a "slow"-triggered multi-start that the warm start won, skip that trigger for this
    # many frames (the warm start then follows the same local plan; failed / capped / slack
    # results still trigger every frame).
    detour_cooldown: int = 3
    # Per-frame wall-time budget (s) for the extra starts (multi-start, backup solver): none is
    # begun after it, so a frame costs at most ~budget + one solve; the first solve always runs.
    # 0 = unlimited (default): the starts are bounded in number anyway, and a wall-clock budget
    # would make offline replay results depend on machine load (not deterministic).
    time_budget: float = 0.0
    max_iter: int = 60  # solver iteration cap per solve (best iterate used, status max_iter)
    # s per solve, IPOPT only (max_cpu_time; fatrop has no time cap). Only hit by pathological
    # problems; when hit, results depend on machine load.
    max_cpu_time: float = 0.2
    tol: float = 1e-6  # solver tolerance (IPOPT tol / fatrop tolerance)
    warm_start: bool = True  # start from the previous solution shifted by one step
    failure_mode: str = "decay"  # "stop" | "decay": command after a failed solve
    decay: float = 0.5  # factor applied to the previous command per failed solve
    # NLP solver: "fatrop" (casadi's structure-exploiting OCP interior point; ~3-4x faster than
    # IPOPT here at the same objective, benchmarks/nmpc.py) or "ipopt" (IPOPT + MUMPS; also
    # warm starts the dynamics multipliers and honours max_cpu_time). Same OCP either way.
    solver: str = "fatrop"
    # Solver for a second round when the best result is failed / capped / needs slack (rare:
    # cold starts next to clusters); "" disables. IPOPT is the more robust of the two there.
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
    min_pixels: int = 150
    max_depth: float = 4.0  # m
    voxel_size: float = 0.03
    dbscan_eps: float = 0.10
    dbscan_min_points: int = 10
    min_cluster_points: int = 20
    match_distance: float = 0.6  # m; a detection within this of a known target is that target
    match_volume_ratio: float = 4.0  # ... and with bounding-box volumes within this ratio
    min_box_side: float = 0.2  # m; box sides are floored to this for the volume test (a face seen
    # head-on has ~zero depth; a fruit box side is >= ~0.25 m)
    border_margin_px: float = 2.0  # clusters reaching this close to the image border are cut off
    # by it (wrong centre and size) and are not used
    max_pose_age: float = 0.2  # s; odometry must bracket the image stamp within this


@dataclass
class MissionConfig:
    """Behaviour tree and target approach (thesis 5.3, 5.4)."""

    pause_s: float = 3.0  # pause beside a reached target
    reach_offset: float = 0.0  # m; reached when x_rover >= x_target + reach_offset (row frame)
    # m travelled without any row in view → end of row. A camera loses the rows ~2 m before their
    # end (its FOV starts ~1 m ahead and the empty test needs a few metres of canopy), so 1.5 m
    # stopped the rover inside the row; 2.5 m takes the body past the last vine.
    end_of_row_distance: float = 2.5
    end_of_row_time: float = 8.0  # s without a row in view → end of row (2.5 m at 0.4 m/s + margin)
    start_on_topic: bool = False  # wait for the start topic even when the bag has none
    fallback_after_s: float = 0.2  # s; rows misaligned / too narrow this long start the fallback;
    # shorter blips hold the rover still (v = w = 0) instead of reversing it
    max_heading_error_deg: float = 75.0  # rover yaw this far from the row frame's direction
    # (e.g. turned around beside an obstacle) makes the rows unusable → hold, then fallback
    recovery_wait_s: float = 5.0  # s; after the fallback manoeuvre ends, hold still this long for
    # usable rows before declaring a mission failure
    target_max_lateral: float = 2.0  # m; targets farther than this across the row frame (e.g. in
    # the neighbouring row, ~2.5 m away at Riseholme) are tracked but not approached


@dataclass
class EvaluateConfig:
    """Metrics from the GPS track (thesis 6.2, 6.4) and commanded-vs-actual statistics."""

    lane: str = "center"  # "center" | "right" | "left"; desired path (thesis 6.4, eq. 5.5/5.6)
    # m; border-to-border width of the free space (what rows.width tracks), needed for right/left
    # lanes (0 = rows.width_init); the lane centre is (row_width/2 - rows.safety_margin)/2 off
    # the row centre, the controller's lane of eq. 5.4/5.5 (rowbag.geo.lane_offset)
    row_width: float = 0.0
    min_fix_status: int = 0  # reject fixes with status below this (-1 no fix)
    min_speed: float = 0.05  # m/s; clearance starts/ends when the rover moves faster than this
    # s; without odometry the speed for that test is taken over a chord of this span (fix-to-fix
    # GPS noise reads as ~0.1 m/s at standstill; over 1 s as ~0.02 m/s)
    speed_span: float = 1.0
    heading_step: float = 0.5  # m along the row over which the GPS heading is taken (fix noise)
    max_lag: float = 2.0  # s; largest command→motion delay searched by cross-correlation
    max_align_gap: float = 0.5  # s; recorded cmd/odometry older than this is "missing" at a frame
    max_fix_sigma: float = 0.0  # m; reject fixes reporting a horizontal std above this (canopy, 6.4); 0 = keep


@dataclass
class BaselineConfig:
    """Peer baseline "SegMin" (thesis 2.2.2, ref. [10]): depth-histogram proportional controller.

    Not the thesis' controller: used only by ``rowbag bench`` as the comparison. The CNN crop
    mask of [10] is replaced by a depth + height (+ optional HSV greenness) mask, since no
    segmentation weights are available offline.
    """

    max_depth: float = 3.5  # m; a pixel is a "near obstacle" closer than this (camera z); must
    # reach the walls of a 4 m pergola lane in the D435 FOV (visible from ≈ 2.6 m)
    min_depth: float = 0.2  # m; closer pixels are sensor artefacts
    min_height: float = 0.45  # m above base_link ground; lower pixels are ground or tall grass, not crop
    use_color: bool = False  # also require the HSV "greenness" range below (CNN-mask stand-in)
    hsv_lower: list[int] = field(default_factory=lambda: [30, 40, 20])  # OpenCV HSV, green foliage
    hsv_upper: list[int] = field(default_factory=lambda: [95, 255, 255])
    stride: int = 2  # pixel subsampling of the depth image before masking
    smooth_sigma: float = 0.03  # Gaussian smoothing of the column histogram, fraction of width
    min_tolerance: float = 0.05  # columns within this fraction of (max-min) above the minimum
    # count as "minimal"; the centre of the widest such run is the desired column
    min_mask_fraction: float = 0.01  # fewer mask pixels than this fraction → no crops seen
    v_max: float = 0.4  # m/s; same limit as the NMPC in the thesis' simulations (6.3)
    w_max: float = 1.0  # rad/s
    k_v: float = 1.0  # v = v_max * (1 - k_v * e^2), e = normalised column offset in [-1, 1]
    k_w: float = 4.0  # w = -k_w * sign(e) * e^2 (quadratic law of [10])
    empty_action: str = "stop"  # "stop" | "straight": command when no crops are seen
    empty_grace_s: float = 6.0  # s; straight on at v_max this long after crops were last seen
    # (the row end leaves the near field ≈ 1.5 m before the rover gets there), then empty_action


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
    epoch: float = 1700000000.0  # s; simulated time of the first message (fixed: deterministic)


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

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)

    def hash(self) -> str:
        """Stable short hash of the full configuration (for reports and regression)."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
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
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        where = f" (line {line + 1})" if line is not None else ""
        raise ConfigError(f"config file {p} is not valid YAML{where}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {p} must hold a mapping of sections")
    return Config.from_dict(data)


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
}


def validate(cfg: Config) -> Config:
    """Range/choice checks that the type system cannot express."""
    for (section, name), choices in _CHOICES.items():
        value = getattr(getattr(cfg, section), name)
        if value not in choices:
            raise ConfigError(f"config key '{section}.{name}' must be one of {choices}, got '{value}'")
    if cfg.rows.voxel_size <= 0:
        raise ConfigError("config key 'rows.voxel_size' must be > 0")
    if cfg.nmpc.horizon < 2:
        raise ConfigError("config key 'nmpc.horizon' must be >= 2")
    if cfg.nmpc.dt <= 0:
        raise ConfigError("config key 'nmpc.dt' must be > 0")
    if cfg.nmpc.v_max < cfg.nmpc.v_min:
        raise ConfigError("config key 'nmpc.v_max' must be >= nmpc.v_min")
    return cfg


def config_schema() -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of the YAML configuration."""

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
        return {"type": "object", "additionalProperties": False, "properties": props}

    schema = for_class(Config)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "rowbag configuration"
    return schema


_SECTIONS = {f.name: f.type for f in dataclasses.fields(Config)}
_SECTIONS = {name: typing.get_type_hints(Config)[name] for name in _SECTIONS}

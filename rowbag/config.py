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
    # pulled in) and the rover swerved. 0.55 rather than min_height: the simulator's grass blade
    # tips (N(0.35, 0.105) m, ~17 % above 0.45 m) still reached the borders at 0.45 (closed loop,
    # 20 m straight rows, seed 0: D435 omega_std 0.068 rad/s at 0.45, 0.036 at 0.55; VLP-16 /
    # D455 0.012 / 0.034, MAE 0.013 / 0.023 / 0.014 m; curved and pergola rows no worse). Trunks
    # and canopies (from ~0.5 m) still reach the band. Set = min_height for the thesis' single
    # band (low crops).
    crop_min_height: float = 0.55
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
    # Short-border refit (lines.fit_pair; our addition): borders fitted more than
    # parallel_spread_deg apart in direction, the shorter of which spreads less than
    # short_border_x_std along x (weighted std; an evenly seen border of length L: L / sqrt(12)),
    # are refitted as a parallel pair whose one slope the longer border sets. Target run seed 100
    # (20 m row, D435, odometry drift), 2.9 m before the row end: the left border was the last
    # vine's canopy edge (0.45 m, a = 0.30) plus five tall-grass points 1 m ahead (x std 0.2 m);
    # the left line tilted to a = 0.26-0.57 against the right row's 0.10-0.16, the rover swerved
    # and later hit a trunk. Borders > 5 deg apart: 3.2 % of that run's two-sided frames (median
    # shorter-border std 0.21 m), 8 % on curved/vlp16/center seed 0 (median 0.74 m: the two
    # sides of a curve, left alone). Refitting every frame > 5 deg apart raised omega_std of
    # that curved run in open loop from 0.033 to 0.042 rad/s; a hard width gate in the refit
    # (weight 0 beyond 0.35 m of the side's median) to 0.072, so there is none.
    parallel_spread_deg: float = 5.0  # deg; 5 = mission.row_heading_max_spread_deg
    short_border_x_std: float = 0.35  # m; 0 = never refit (the thesis' independent fits)
    safety_margin: float = 0.30  # R_m in eq. 5.4 (m)
    lane: str = "middle"  # "middle" | "right" | "left" (eq. 5.5 / 5.6)
    max_line_angle_deg: float = 55.0  # misaligned when a border is steeper than this from x
    max_obstacles: int = 50  # bound on obstacle points handed to the NMPC
    obstacle_margin: float = 0.05  # m; occupied points this far inside the lane lines are obstacles
    # Obstacle solidity (perceive/obstacles.py, issue 8): only voxels of a solid body are
    # obstacles. A body (8-connected zone of the occupancy grid) is solid when it is wide: the
    # larger side of its bounding box >= obstacle_min_extent, or tall: its voxels span
    # >= obstacle_min_rise in z (top layer - bottom layer + 1). Measured on simulated straight rows
    # with tall grass (blades N(0.35, 0.105) m; 40 frames over 20 m, seeds 0 / 1, labelled by
    # mesh kind; a frame counts when a grass voxel lies on the rover path |y| < 0.6 m, x < 5 m):
    # no test 45 / 60 % (D435), 45 / 45 % (VLP-16), 43 / 50 % (D455) of frames; 0.30 m / 0.30 m:
    # 2.5 / 5 %, 0 / 0 %, 0 / 0 %. A 0.25 m rise left 12.5 / 12.5 % on the D435 (single blades up
    # to ~0.7 m, smeared by depth noise), 0.25 m extent as well 12.5 / 17.5 %. With the in-lane
    # 0.5 m box and 1.75 m person of sim.place_obstacles, their nearest voxel was kept (within
    # 1 mm) in every frame that saw them nearer than 3.6 m (the 0.5 m box shows only 1-2 layers
    # above min_height). Closed loop (rowbag bench, straight 20 m, seed 0) obstacle points on the lane
    # path went from 19-23 % of NMPC frames to 0. Bodies both narrower and lower than these
    # (top below min_height + 0.30 m) are taken for vegetation. Either 0: every body is solid.
    obstacle_min_extent: float = 0.30  # m; wide bodies (boxes, people) are obstacles
    obstacle_min_rise: float = 0.30  # m; tall bodies (posts, trunks edge-on) are obstacles
    # Also require obstacle cells to survive a morphological opening of the occupancy grid with a
    # square of this many cells (1 = off). The solidity test above replaces it: an opening drops
    # blades, but also the one-cell-thin rings a VLP-16 leaves on a box face and thin posts.
    obstacle_open: int = 1
    # Low obstacles (perceive/low_obstacles.py, issue 15): bodies below min_height (boxes, stones,
    # a lying person), found in the band under the row crop by surface continuity, not by height
    # alone. false: the thesis' single threshold (nothing below min_height is seen).
    obstacle_low: bool = True
    obstacle_low_reach: float = 4.5  # m; x extent of the low band in front of the rover
    obstacle_low_lateral: float = 1.2  # m; |y| extent of the low band
    obstacle_low_floor: float = -0.6  # m; bottom of the band in base_link (slopes, a pitched rover)
    # clouds with more points are scanned for the band with a regular stride (a 640x480 camera
    # cloud: every 4th column, ~0.44 deg, like the 4x-decimated stream; 0 = every point)
    obstacle_low_max_points: int = 80000
    obstacle_ground_tile: float = 0.30  # m; tile of the local ground estimate
    obstacle_ground_step: float = 0.08  # m; a tile this much above a neighbour is a body's top
    obstacle_ground_clearance: float = 0.06  # m above the local ground: candidate points
    # deg; azimuth / elevation bins of the sensor's view. Finer than the sensors' spacing (VLP-16
    # 0.2 deg, decimated D435 0.43 deg): at 0.5 deg a bin's front is the nearest of several
    # blades, which smooths a dense patch into a wall (simulated patches, VLP-16: 8 / 86 frames
    # false at 0.5 deg, 0 / 86 at 0.25 deg; benchmarks/obstacles.py).
    obstacle_face_bin_deg: float = 0.25
    obstacle_face_max_gap: int = 2  # empty bins a run may bridge (cameras sparser than the bins)
    obstacle_face_step: float = 0.04  # m; neighbouring fronts of one face differ by less than this
    obstacle_face_step_per_m: float = 0.01  # m per m of range added to it (depth noise)
    # m per m^2 of range added to the step, half of it to the roughness: stereo depth noise grows
    # with range squared (simulated D435: 6-8 cm at 3.5-4 m, where low faces were missed). 0.003
    # for RGB-D cameras: D435 recall on a 0.15 m box 33 -> 36 of 36 frames, stone 30 -> 35; on a
    # VLP-16 it let grass patches / weeds through (false 1 -> 6, 2 -> 9 of 86 frames), so 0 here.
    obstacle_face_step_per_m2: float = 0.0
    obstacle_min_face_width: float = 0.12  # m; a face at least this wide across the view is solid
    obstacle_min_body_height: float = 0.10  # m above the ground the face must reach
    obstacle_face_min_bins: int = 4  # ... and hold at least this many bins with a return
    obstacle_face_roughness: float = 0.015  # m; mean |step| between its fronts at most this
    obstacle_face_roughness_per_m: float = 0.006  # m per m of range added to it
    # Above the grass: only voxels at least this high take the solidity test above
    # (obstacle_min_extent / obstacle_min_rise); everything lower takes the low-band test, whose
    # band reaches up to here. Blades to 0.7 m in the lane formed 0.3 m wide zones above
    # min_height (issue 15).
    obstacle_solid_min_height: float = 0.75
    # The thesis' "Input Seg" variant (5.2.1, last paragraph; perceive/vegetation.py): for RGB-D
    # input, row borders from the crop points only, obstacles from the whole cloud. "off" (the
    # thesis found no benefit in simulation, tables 6.5 / 6.6), "exg" (excess-green index, no
    # model) or "onnx" (seg_model, onnxruntime: pip install 'rowbag[seg]').
    input_seg: str = "off"
    exg_threshold: float = 0.08  # (2G - R - B) / (R + G + B) above this is crop
    exg_min_brightness: float = 60.0  # R + G + B below this (shadow, sensor black) is not crop
    seg_model: str = ""  # path of the ONNX model (input_seg "onnx")
    seg_input_size: list[int] = field(default_factory=lambda: [320, 240])  # model input width, height
    seg_crop_class: int = 1  # class id of the crop in the model's output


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
    # Before the obstacle solidity test (rows.obstacle_min_extent / obstacle_min_rise), with the
    # simulator's tall grass (default) omega_std on straight rows was 0.08-0.16 rad/s: grass
    # blades above rows.min_height reached the NMPC as obstacle points on the lane path in ~20 %
    # of frames and it detoured or slowed for them (rowbag bench "why"; that test took them to
    # 0, see RowsConfig); without grass (sim.grass_patches 0) 0.013 / 0.030 / 0.029 rad/s
    # (VLP-16 / D435 / D455, 20 m, seed 0).
    # Not controller chatter: scaling the du_0 R-term by (dt / frame period)^2 (the command is
    # applied for one frame, not one step) gave 0.035 rad/s on the cameras, no better.
    k_lane: float = 1.0  # K_lane, eq. 5.16
    k_orientation: float = 1.0  # K_orientation, eq. 5.16
    k_lin: float = 1.0  # K_lin, diagonal of R in eq. 5.13 (per (m/s)^2 of change per step)
    k_ang: float = 2.0  # K_ang, diagonal of R (per (rad/s)^2 of change per step)
    k_travel: float = 10.0  # K_travel, eq. 5.15 (per metre travelled along the mid line)
    # Heading cap (not in the thesis, which gives no weights): k_heading * (sin(theta -
    # theta_lane) / sin(heading_cap))^8 per step (rowbag.control.objective.heading_cap_cost): ~0
    # below the cap, 1 at it, 18 at 1.5x. Closed loop (rowbag bench, right lane from a start on
    # the row centre, pergola, D435/D455): without it the NMPC turned ~0.7 rad into the lane, the
    # camera lost the left wall and the run failed; with it both complete. Only in the NLP
    # without obstacle slots (no obstacle point within reach): obstacle avoidance may need to
    # turn further (with the cap on, a box met in the lane was no longer passed: the rover
    # stopped in front of it). 0.45 rather than 0.3 rad: at 0.3 the lane change is slower (MAE
    # 0.15 vs 0.09 m in the 6 m pergola right lane). Raising K_orientation to 4 instead also
    # fixed the lane change, but the rover then stopped for good in front of tall grass seen
    # as obstacle points. 0 disables it (the thesis' eq. 5.16 exactly).
    k_heading: float = 1.0
    heading_cap: float = 0.45  # rad
    obstacle_radius: float = 0.35  # R in eq. 5.12 (m): rover half-width plus clearance
    # Obstacle memory (not in the thesis; used only when the caller passes the odometry pose to
    # NmpcController.solve): obstacle points are kept in the odometry frame, on a grid of this
    # cell size, until they are behind the rover (x < -R) or out of reach. Measured (closed loop,
    # 20 m straight row, Jackal, one 0.5 m box on the lane centre): the sensors stop seeing the
    # box close in, VLP-16 (mast 0.75 m, lowest beam -15 deg) sees only its top beyond x = 1.03 m
    # and nothing once its far face is nearer; D435 loses it with its near face at 0.52 m. The
    # NMPC, given only this frame's points, then planned straight through the box at 0.4 m/s and
    # hit it (all three sensors). 0 disables the memory.
    obstacle_memory_cell: float = 0.05  # m
    # A remembered point (one the sensor no longer reports) is used only once it was seen in this
    # many frames (within 2 cells of each other, odometry frame). Not in the thesis. Closed loop
    # (rowbag bench, right lanes, 20 m): a single blade of tall grass that passed the solidity
    # test (rows.obstacle_min_rise) in ONE frame stayed in the memory on the lane path; the NMPC
    # squeezed between it and the row, then stood still for good (straight vlp16/d435 seeds 1-3).
    # Real obstacles are seen in tens of frames before they leave the field of view. 1: every
    # point is remembered (the behaviour before).
    obstacle_memory_min_views: int = 2
    # m; points are remembered up to this range (the NMPC uses those within its reach, ~2.1 m).
    # A VLP-16 on a 0.75 m mast sees a 0.20 m box only from ~2.1 m on: remembered only within
    # reach, it was never remembered and the rover drove into it (issue 15, closed loop). 3.0
    # rather than 4.5: at 4.5 grass-patch points seen as faces 3-4.5 m ahead were remembered and
    # the rover stopped for good (rowbag bench reduced, riseholme VLP-16 centre: v_avg 0.13).
    obstacle_memory_range: float = 3.0
    # Radius (m) of the straight-ahead guard (NmpcController.free_distance: how far the rover may
    # drive straight on before a remembered point comes this close to base_link; the mission's
    # coast stops on it, mission.coast_stop_distance). Not in the thesis. Smaller than R: R is the
    # clearance the NMPC keeps over a 4 s plan, the guard only has to stop the body (Jackal
    # half-width 0.215 m) in front of what a camera lost close in (a box on the path). Closed loop
    # (rowbag bench, curved/d435/right seed 1, 20 m): with R the coast at the row end stopped for
    # leaves of the curving wall 0.33-0.35 m beside the straight path, 1.1 m before the end, and
    # the run did not complete (with the parallel-refit row detector: stopped at 19.2 m, 20.5 m
    # with 0.30); right lanes 60/60 complete, 0 collisions with it; the closed-loop box test still
    # stops cleanly. 0 = R.
    guard_radius: float = 0.30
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
    # s per solve, IPOPT only (max_cpu_time; fatrop has no time cap); 0 = no cap (default): a CPU
    # time cap makes results depend on machine load (closed-loop runs diverged under load with
    # 0.2), and max_iter bounds every solve anyway.
    max_cpu_time: float = 0.0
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
    # target-coloured pixels needed for a detection; 60 = a 0.3 m box near max_depth (4 m) in the
    # simulator's 160x90 images (150 missed a box the rover passed, closed-loop target rows)
    min_pixels: int = 60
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
    # A view is truncated (extent a lower bound, see rowbag.mission.targets) when at least
    # occlusion_min_pixels pixels within occlusion_ring_px of the box's image region are either
    # target-coloured beyond max_depth, or non-target, occlusion_margin nearer than the box's
    # nearest point and occluder_min_height above its bottom (lower: the ground in front of it).
    occlusion_margin: float = 0.10  # m; well above the depth noise at 4 m, below a box's depth
    occluder_min_height: float = 0.08  # m; above ground undulation between the box and the occluder
    occlusion_ring_px: int = 2
    occlusion_min_pixels: int = 3  # isolated noisy depth pixels do not occlude
    # s; the weight of a target's past views decays with this time constant (the odometry frame
    # drifts, so old views disagree with the current one); <= 0: all views count alike. 3 s = the
    # last ~1.2 m of approach at 0.4 m/s, ~20 views at 15 Hz with a third dropped.
    view_memory_s: float = 3.0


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
    fallback_after_s: float = 0.2  # s; rows misaligned / too narrow, or lane lines the NMPC rejects
    # (bad_input, e.g. crossed borders), this long start the fallback; shorter blips hold the rover
    # still (v = w = 0; the NMPC's own safe command on bad_input) instead of reversing it
    max_heading_error_deg: float = 75.0  # rover yaw this far from the row frame's direction
    # (e.g. turned around beside an obstacle) makes the rows unusable → hold, then fallback
    # deg; during a fallback, rows count as usable again only with the rover this close to the row
    # frame's heading (at most max_heading_error_deg): handing back at the edge of the limit let
    # the NMPC turn the rover away again, fallback and NMPC alternating every ~0.5 s
    resume_heading_error_deg: float = 30.0
    recovery_wait_s: float = 5.0  # s; after the fallback manoeuvre ends, hold still this long for
    # usable rows before declaring a mission failure
    target_max_lateral: float = 2.0  # m; targets farther than this across the row from the rover
    # (e.g. in the neighbouring row, ~2.5 m away at Riseholme) are tracked but not approached
    # s; time constant with which the row frame's heading follows the row direction seen in frames
    # whose lane lines agree (odometry yaw drift, see rowbag.mission.approach); <= 0 keeps it fixed
    # at the row start as in thesis 5.3. 2 s averages ~30 frames of lane-slope noise; the lag at a
    # 0.01 rad/s gyro drift is 0.02 rad.
    row_heading_tau: float = 2.0
    row_heading_max_spread_deg: float = 5.0  # lane lines differing more in direction than this
    # (one bent by a box or a canopy gap) do not update the row heading
    # rad/s; the row frame's heading turns at most this fast: odometry yaw drift is ~0.01 rad/s
    # (0.015 in the drift tests), while wrong lines (a box or the row end taken for a border)
    # would drag the frame, and with it the heading check, round with the rover
    row_heading_max_rate: float = 0.05
    # deg; lane lines pointing farther than this from the row frame's heading do not become the
    # fallback goal (which takes the row frame's heading): after a swerve on one wrong border the
    # goal yaw was the rover's own, and the fallback aligned it across the row
    goal_max_heading_error_deg: float = 20.0
    same_stop_distance: float = 0.3  # m; a target whose along-row position is within this of an
    # approached one is not approached again (the rover stood there already): the mission's guard
    # against a box labelled twice (thesis 6.4: 2 of 14 boxes double-stopped). 0.3 m = the stop
    # tolerance of issue 6; two boxes this close along the row are served by one stop
    # Coasting (rows absent, before end of row): drive on along the row frame's heading, not the
    # rover's own (after a swerve it points at the end post). w = coast_k_heading * heading error,
    # bounded by coast_w_max; while the error exceeds coast_max_heading_error_deg, v = 0 (turn on
    # the spot). Defaults: measured in closed loop (straight/d435/right, see the mission report).
    coast_k_heading: float = 1.0  # 1/s; 0.2 rad off → 0.2 rad/s
    coast_w_max: float = 0.3  # rad/s; the NMPC's typical in-row yaw rates, far below w_max
    coast_max_heading_error_deg: float = 20.0  # deg; beyond this the rover turns before moving on
    # Standstill guard (not in the thesis, which has none): frames of row navigation ("navigating")
    # commanding |v| < blocked_speed for blocked_after_s s in a row, with no target approach or
    # pause, emit a counted "blocked" event and hand over to the fallback: back off to the lane
    # centre blocked_backoff metres behind the rover and re-align, then the NMPC restarts cold
    # (its obstacle memory kept). Without drivable lane lines in that frame (e.g. a coast / hold
    # livelock) the mission fails at once: the fallback to the last accepted lane centre drives
    # blind, and did hit trunks so (curved 6 m row, D435). In a side lane (rows.lane right / left) the goal and the NMPC's
    # lane lines are those of the whole row gap (both borders moved in by rows.safety_margin)
    # until the rover has travelled blocked_clear_distance from the block, so that it may pass
    # what blocks its half of the gap. More than blocked_recoveries blocks before that distance
    # fail the mission (reason "blocked"). Fallback frames neither count nor end a standstill (a
    # coast / hold / fallback livelock is one). Closed loop (rowbag bench, right lanes, 20 m):
    # the NMPC stood still in front of tall grass taken for an obstacle (the VLP-16 no longer
    # sees it close in; the memory keeps it) for the rest of the run, state "navigating", no
    # event. 5 s: well above a hold (fallback_after_s) or a coast turn on the spot (< 2 s);
    # target pauses are not counted.
    blocked_after_s: float = 5.0  # s; <= 0 disables the guard
    blocked_speed: float = 0.02  # m/s; |v| below this counts as standing still
    blocked_recoveries: int = 1  # fallbacks for a standstill before the mission fails
    # m; the rover stops ~R = 0.35 m before a point; 1 m back gives the NMPC's 1.6 m horizon room
    # to plan around it (the fallback reverses over ground it has just driven)
    blocked_backoff: float = 1.0
    # m travelled from the block that ends the whole-row pass and resets the count: past a
    # ~0.5 m body ~1 m ahead of the stop
    blocked_clear_distance: float = 2.0
    # m; coasting stops when a remembered obstacle point (NMPC obstacle memory) lies within R of
    # the straight path this close ahead: the cameras lose rows and obstacle at ~0.5 m, and the
    # coast drove into the box (closed loop, 20 m rows: 5-13 collisions without this, 0 with it)
    coast_stop_distance: float = 0.5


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
class ReplayConfig:
    """``rowbag replay`` execution (not in the thesis): how, never what, is computed; the
    outputs are byte-identical for every value."""

    # Pipelined replay (rowbag.replay_prefetch): worker processes read, CRC-check, decompress,
    # decode and reduce (row detection steps 1-6) MCAP chunks ahead of the navigator.
    # "auto": on for indexed MCAP bags with a PointCloud2 topic holding >= pipeline_min_mb of
    # chunk data (below that, starting the workers costs more than it saves) while at least
    # pipeline_min_idle_cpus CPUs are idle (benchmarks/replay.py on 2 CPUs: ~30 % faster than
    # serial with both idle, 20-30 % slower while other sessions keep one busy, where the
    # workers only add CPU time); "on": whenever the bag allows it; "off": the serial replay.
    pipeline: str = "auto"
    pipeline_min_mb: float = 150.0  # MB of (uncompressed) chunk data for "auto" (benchmarks/replay.py)
    pipeline_min_idle_cpus: float = 1.5  # idle CPUs (over 0.1 s at the start) for "auto"; 0: no check
    workers: int = 2  # prefetch worker processes, each reading whole chunks (0: the serial replay)
    prefetch_chunks: int = 3  # chunks in flight per worker (bounds memory: window x chunk results)
    # Niceness added to the worker processes: the navigator in the main process is the critical
    # path, the workers run ahead in the CPU time it leaves (0: same priority).
    worker_nice: int = 5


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

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)

    def hash(self) -> str:
        """Stable short hash of the configuration that shapes results (for reports and
        regression): every section but ``replay``, which only says how replay runs."""
        data = self.to_dict()
        data.pop("replay")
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
    ("replay", "pipeline"): ["auto", "on", "off"],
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

"""One-line help for every configuration key: description, unit and where the default comes
from (a thesis section or equation, or rowbag's choice; the reasons and measurements behind
rowbag's own choices are in docs/defaults.md). Used by ``rowbag config`` (YAML comments), the
configuration schema (descriptions) and ``rowbag config --explain KEY``; a test checks that
every key has an entry. Keys added to rowbag/config.py get their line here."""

from __future__ import annotations

ROWBAG = "rowbag's choice"

# dotted key: (description, unit ("" = none), source of the default)
HELP: dict[str, tuple[str, str, str]] = {
    'topics.cloud': ('PointCloud2 topic ("" = detected from message types)', '', ROWBAG),
    'topics.rgb': ('Colour image topic ("" = detected)', '', ROWBAG),
    'topics.depth': ('Depth image topic ("" = detected)', '', ROWBAG),
    'topics.camera_info': ('CameraInfo topic ("" = detected)', '', ROWBAG),
    'topics.gps': ('NavSatFix topic ("" = detected)', '', ROWBAG),
    'topics.odom': ('Odometry topic ("" = detected)', '', ROWBAG),
    'topics.cmd_vel': ('Recorded velocity command topic ("" = detected)', '', ROWBAG),
    'topics.start': ('std_msgs/Empty or Bool topic that starts the mission', '', 'thesis 5.4'),
    'topics.cancel': ('Topic that cancels the mission', '', ROWBAG),
    'frames.base_frame': ('The rover body frame all sensors are transformed into', '', ROWBAG),
    'frames.sensor_translation': ('Fallback sensor position in base_link when the bag has no /tf_static for it', 'm', ROWBAG),
    'frames.sensor_rpy': ('Fallback sensor roll, pitch, yaw in base_link (default: a camera optical frame)', 'rad', ROWBAG),
    'frames.cloud_scale': ('Multiply cloud coordinates by this to get metres', '', 'thesis 5.2.1 step 1'),
    'rows.voxel_size': ('Voxel size of the cloud filter, also the occupancy-grid cell', 'm', 'thesis 5.2.1 ("e.g., 5 cm")'),
    'rows.max_range': ('Crop points farther than this (x) — camera depth loses precision', 'm', ROWBAG),
    'rows.max_lateral': ('Crop |y| beyond this (neighbouring rows)', 'm', ROWBAG),
    'rows.min_height': ('Points lower than this above the ground are dropped (ground, traversable grass)', 'm', 'thesis 5.2.1 (minimum height threshold)'),
    'rows.crop_min_height': ('Only voxels at least this high are crop (grid, borders, width); lower ones are obstacles only', 'm', ROWBAG),
    'rows.max_height': ('"sky" crop — keeps the pergola canopy out of the grid', 'm', ROWBAG),
    'rows.min_x': ('Points behind the rover are ignored', 'm', ROWBAG),
    'rows.outlier_neighbors': ('Statistical outlier removal: neighbours considered (open3d)', '', ROWBAG),
    'rows.outlier_std_ratio': ('Statistical outlier removal: std multiplier', '', ROWBAG),
    'rows.outlier_method': ('Outlier filter: "lattice" (neighbour count on the voxel lattice) or "open3d"', '', ROWBAG),
    'rows.empty_fraction': ('The row is empty below this fraction of the points of step 4', '', 'thesis 5.2.1 step 7'),
    'rows.min_points': ('The row is also empty below this many points', 'points', ROWBAG),
    'rows.morph_close': ('Closing kernel filling gaps between foliage', 'cells', ROWBAG),
    'rows.morph_open': ('Opening kernel removing isolated noise', 'cells', ROWBAG),
    'rows.hole_min_gap': ("A gap in a single contour's y-profile this wide splits it", 'm', ROWBAG),
    'rows.hole_run_fraction': ('Angular bins seeing at least this fraction of the deepest range form the hole', '', ROWBAG),
    'rows.min_border_points': ('A border needs more unique points than this', 'points', 'thesis 5.2.1 ("e.g., 5")'),
    'rows.min_width': ('"row too narrow" below this median width', 'm', ROWBAG),
    'rows.width_init': ('Initial row-width estimate (Riseholme ≈ 2.5 m)', 'm', ROWBAG),
    'rows.width_gain': ('Gain K of the row-width tracking', '', 'thesis eq. 5.1'),
    'rows.weight_range': ('Weight of a border point by its range in the line fit', '1/m', ROWBAG),
    'rows.weight_width': ('Weight of the width term in the line fit', '1/m²', ROWBAG),
    'rows.fit_iterations': ('Re-weighting passes of the width term', '', ROWBAG),
    'rows.parallel_spread_deg': ('Borders differing more in direction than this are refitted as parallel', 'deg', ROWBAG),
    'rows.short_border_x_std': ('A border whose points spread less than this along x is refitted (0 = never)', 'm', ROWBAG),
    'rows.safety_margin': ('Safety margin R_m: borders moved in by this for the lane lines', 'm', 'thesis eq. 5.4'),
    'rows.lane': ('Lane the NMPC follows: "middle" | "right" | "left"', '', 'thesis eq. 5.5/5.6'),
    'rows.max_line_angle_deg': ('Rows are misaligned when a border is steeper than this from x', 'deg', ROWBAG),
    'rows.max_obstacles': ('Bound on obstacle points handed to the NMPC', 'points', ROWBAG),
    'rows.obstacle_margin': ('Occupied points this far inside the lane lines are obstacles', 'm', ROWBAG),
    'rows.obstacle_min_extent': ('Wide bodies (boxes, people) are obstacles', 'm', ROWBAG),
    'rows.obstacle_min_rise': ('Tall bodies (posts, trunks edge-on) are obstacles', 'm', ROWBAG),
    'rows.obstacle_open': ('Obstacle cells must survive an opening with a square of this size (1 = off)', 'cells', ROWBAG),
    'nmpc.horizon': ('Prediction horizon T_H', 'steps', ROWBAG),
    'nmpc.dt': ('Time per prediction step (the controller runs at the frame rate)', 's', ROWBAG),
    'nmpc.v_max': ('Largest forward speed', 'm/s', 'thesis 6.3'),
    'nmpc.v_min': ('No reversing inside a row (the fallback controller may reverse)', 'm/s', ROWBAG),
    'nmpc.w_max': ('Skid-steer rovers of this size turn ~1 rad/s in place', 'rad/s', ROWBAG),
    'nmpc.k_lane': ('Weight K_lane of the distance to the lane centre', '', 'thesis eq. 5.16 (value: rowbag)'),
    'nmpc.k_orientation': ('Weight K_orientation of the heading error', '', 'thesis eq. 5.16 (value: rowbag)'),
    'nmpc.k_lin': ('Weight K_lin of linear-speed changes (diagonal of R)', '', 'thesis eq. 5.13 (value: rowbag)'),
    'nmpc.k_ang': ('Weight K_ang of turn-rate changes (diagonal of R)', '', 'thesis eq. 5.13 (value: rowbag)'),
    'nmpc.k_travel': ('Weight K_travel of the distance travelled', '', 'thesis eq. 5.15 (value: rowbag)'),
    'nmpc.k_heading': ('Weight of the heading cap (a steep cost beyond heading_cap from the lane direction)', '', ROWBAG),
    'nmpc.heading_cap': ('Heading error from the lane direction at which the cap cost rises', 'rad', ROWBAG),
    'nmpc.obstacle_radius': ('Obstacle clearance radius R', 'm', 'thesis eq. 5.12'),
    'nmpc.obstacle_memory_cell': ('Cell size of the obstacle memory in the odometry frame', 'm', ROWBAG),
    'nmpc.obstacle_memory_min_views': ('A remembered obstacle point is used once seen in this many frames', 'frames', ROWBAG),
    'nmpc.guard_radius': ('Radius of the straight-ahead guard against remembered points', 'm', ROWBAG),
    'nmpc.slack_weight': ('Cost per m² of obstacle-constraint violation', '', ROWBAG),
    'nmpc.max_obstacles': ('Candidate obstacle points per solve, most relevant first', 'points', ROWBAG),
    'nmpc.obstacles_per_step': ('Obstacle constraints per prediction step after screening', 'points', 'thesis eq. 5.12'),
    'nmpc.max_resolves': ('Re-selections per solve when the check above finds a violation', '', ROWBAG),
    'nmpc.detour_trigger': ('Multi-start when the plan travels less than this fraction of v_max T_H', '', ROWBAG),
    'nmpc.detour_turn_rate': ('Largest turn rate of the detour guess', 'rad/s', ROWBAG),
    'nmpc.detour_margin': ('Beyond R at which the detour guess passes the outermost point', 'm', ROWBAG),
    'nmpc.detour_cooldown': ('Frames a "slow" multi-start trigger is skipped after the warm start won', 'frames', ROWBAG),
    'nmpc.time_budget': ('Per-frame wall-time budget for extra starts', 's', ROWBAG),
    'nmpc.max_iter': ('Solver iteration cap per solve (best iterate used, status max_iter)', '', ROWBAG),
    'nmpc.max_cpu_time': ('CPU time per solve (IPOPT only)', 's', ROWBAG),
    'nmpc.tol': ('Solver tolerance (IPOPT tol / fatrop tolerance)', '', ROWBAG),
    'nmpc.warm_start': ('Start from the previous solution shifted by one step', '', ROWBAG),
    'nmpc.failure_mode': ('"stop" | "decay": command after a failed solve', '', ROWBAG),
    'nmpc.decay': ('Factor applied to the previous command per failed solve', '', ROWBAG),
    'nmpc.solver': ('NLP solver: "fatrop" or "ipopt"', '', ROWBAG),
    'nmpc.backup_solver': ('Solver for a second round when the best result failed or needs slack', '', ROWBAG),
    'fallback.k_lin': ('Gain of the linear speed on the position error', '1/s', ROWBAG),
    'fallback.k_ang': ('Gain of the turn rate on the heading error', '1/s', ROWBAG),
    'fallback.v_max': ('Largest speed of the fallback controller', 'm/s', ROWBAG),
    'fallback.w_max': ('Largest turn rate of the fallback controller', 'rad/s', ROWBAG),
    'fallback.position_tolerance': ('Phase 1 (move to the lane centre) done within this', 'm', ROWBAG),
    'fallback.yaw_tolerance': ('Phase 2 (rotate to the row direction) done within this', 'rad', ROWBAG),
    'fallback.turn_in_place': ('Heading error beyond which the fallback turns in place', 'rad', ROWBAG),
    'fallback.timeout': ('Fallback gives up (mission failure) after this', 's', ROWBAG),
    'targets.hsv_lower': ('Lower HSV bound of the target colour (OpenCV, H 0-179)', '', ROWBAG),
    'targets.hsv_upper': ('Upper HSV bound of the target colour', '', ROWBAG),
    'targets.min_pixels': ('Target-coloured pixels needed for a detection', 'px', ROWBAG),
    'targets.max_depth': ('Target pixels farther than this are ignored', 'm', ROWBAG),
    'targets.voxel_size': ('Voxel size of the target points before clustering', 'm', ROWBAG),
    'targets.dbscan_eps': ('DBSCAN neighbourhood radius', 'm', ROWBAG),
    'targets.dbscan_min_points': ('DBSCAN core-point neighbours', 'points', ROWBAG),
    'targets.min_cluster_points': ('Smaller clusters are not targets', 'points', ROWBAG),
    'targets.match_distance': ('A detection within this of a known target is that target', 'm', ROWBAG),
    'targets.match_volume_ratio': ('A match also needs bounding-box volumes within this ratio', '', ROWBAG),
    'targets.min_box_side': ('Box sides are floored to this for the volume test (a face seen head-on has no depth)', 'm', ROWBAG),
    'targets.border_margin_px': ('Clusters this close to the image border are cut off and ignored', 'px', ROWBAG),
    'targets.max_pose_age': ('Odometry must bracket the image stamp within this', 's', ROWBAG),
    'targets.occlusion_margin': ('An occluder is this much nearer than the box (above the depth noise at 4 m)', 'm', ROWBAG),
    'targets.occluder_min_height': ('Above ground undulation between the box and the occluder', 'm', ROWBAG),
    'targets.occlusion_ring_px': ('Width of the ring around a target searched for occluders', 'px', ROWBAG),
    'targets.occlusion_min_pixels': ('Occluding pixels needed (isolated noisy pixels do not occlude)', 'px', ROWBAG),
    'targets.view_memory_s': ("Time constant with which a target's past views lose weight (odometry drift)", 's', ROWBAG),
    'mission.pause_s': ('Pause beside a reached target', 's', 'thesis 5.4'),
    'mission.reach_offset': ('Reached when x_rover >= x_target + reach_offset (row frame)', 'm', ROWBAG),
    'mission.end_of_row_distance': ('Distance travelled without any row in view that ends the row', 'm', ROWBAG),
    'mission.end_of_row_time': ('Time without any row in view that ends the row', 's', ROWBAG),
    'mission.start_on_topic': ('Wait for the start topic even when the bag has none', '', 'thesis 5.4'),
    'mission.fallback_after_s': ('Rows misaligned / too narrow this long hands over to the fallback', 's', 'thesis 5.4 (value: rowbag)'),
    'mission.max_heading_error_deg': ('Rover yaw this far from the row direction triggers the fallback', 'deg', ROWBAG),
    'mission.resume_heading_error_deg': ('The NMPC resumes once the yaw error is below this', 'deg', ROWBAG),
    'mission.recovery_wait_s': ('After the fallback manoeuvre, wait this long for usable rows before failing', 's', ROWBAG),
    'mission.target_max_lateral': ('Targets farther than this across the row are tracked but not approached', 'm', ROWBAG),
    'mission.row_heading_tau': ('Time constant of the row-direction average', 's', ROWBAG),
    'mission.row_heading_max_spread_deg': ('Lane lines differing more in direction than this do not update the row heading', 'deg', ROWBAG),
    'mission.row_heading_max_rate': ('Lane lines turning faster than this do not update the row heading', 'rad/s', ROWBAG),
    'mission.goal_max_heading_error_deg': ('Lane lines farther than this from the row heading do not become the fallback goal', 'deg', ROWBAG),
    'mission.same_stop_distance': ('A target this close along the row to one already reached is the same stop', 'm', ROWBAG),
    'mission.coast_k_heading': ('Heading gain while coasting without rows', '1/s', ROWBAG),
    'mission.coast_w_max': ("The NMPC's typical in-row yaw rates, far below w_max", 'rad/s', ROWBAG),
    'mission.coast_max_heading_error_deg': ('Beyond this the rover turns before moving on', 'deg', ROWBAG),
    'mission.blocked_after_s': ('Standing still this long in front of an obstacle starts a recovery (<= 0: off)', 's', ROWBAG),
    'mission.blocked_speed': ('|v| below this counts as standing still', 'm/s', ROWBAG),
    'mission.blocked_recoveries': ('Recoveries from a standstill before the mission fails', '', ROWBAG),
    'mission.blocked_backoff': ('Distance backed off before a recovery', 'm', ROWBAG),
    'mission.blocked_clear_distance': ('Distance from the block that ends the recovery pass', 'm', ROWBAG),
    'mission.coast_stop_distance': ('Coasting stops for a remembered obstacle this close ahead on the path', 'm', ROWBAG),
    'evaluate.lane': ('Desired path: "center" | "right" | "left"', '', 'thesis 6.4, eq. 5.5/5.6'),
    'evaluate.row_width': ('Free border-to-border width for right/left lanes (0 = rows.width_init)', 'm', 'thesis eq. 5.4/5.5'),
    'evaluate.min_fix_status': ('Reject fixes with status below this (-1 no fix)', '', ROWBAG),
    'evaluate.min_speed': ('Clearance starts/ends when the rover moves faster than this', 'm/s', ROWBAG),
    'evaluate.speed_span': ('Chord over which the GPS speed is taken without odometry', 's', ROWBAG),
    'evaluate.heading_step': ('Along the row over which the GPS heading is taken (fix noise)', 'm', ROWBAG),
    'evaluate.max_lag': ('Largest command→motion delay searched by cross-correlation', 's', ROWBAG),
    'evaluate.max_align_gap': ('Recorded cmd/odometry older than this is "missing" at a frame', 's', ROWBAG),
    'evaluate.max_fix_sigma': ('Reject fixes reporting a larger horizontal std (0 = keep all)', 'm', ROWBAG),
    'evaluate.lag_min_correlation': ('A lag is reported only where the cross-correlation peak reaches this', '', ROWBAG),
    'evaluate.max_row_distance': ('A row that no fix comes this close to is an input error', 'm', ROWBAG),
    'evaluate.min_pass_length': ('Shorter stretches through a row gap are not passes', 'm', ROWBAG),
    'evaluate.vine_smoothing': ('Bandwidth of the smooth row line through the surveyed vines', 'm', ROWBAG),
    'evaluate.vine_step': ('Vertex spacing of the vine-row and gap polylines', 'm', ROWBAG),
    'evaluate.gap_tolerance': ('Track-fitted passes this close across the rows share a gap', 'm', ROWBAG),
    'sim.origin_lat': ("Latitude of the synthetic worlds' geo-origin", 'deg', ROWBAG),
    'sim.origin_lon': ("Longitude of the synthetic worlds' geo-origin", 'deg', ROWBAG),
    'sim.origin_alt': ('Altitude of the geo-origin', 'm', ROWBAG),
    'sim.rows': ('Vine rows of the synthetic worlds (lanes = rows - 1)', '', ROWBAG),
    'sim.row_spacing': ('Row spacing of the straight and curved worlds', 'm', 'thesis 6.4 (2-2.5 m)'),
    'sim.pergola_row_spacing': ('Row spacing of the pergola world', 'm', 'thesis 6.4 (≈ 4 m)'),
    'sim.row_length': ('Length of the synthetic rows', 'm', ROWBAG),
    'sim.curve_radius': ('Radius of the middle lane of the curved world', 'm', ROWBAG),
    'sim.vine_spacing': ('Distance between vines along a row', 'm', ROWBAG),
    'sim.pole_every': ('A pole every this many vines, and at both row ends', '', ROWBAG),
    'sim.foliage_bottom': ('Lowest leaves above the ground', 'm', ROWBAG),
    'sim.foliage_top': ('Mean canopy top', 'm', ROWBAG),
    'sim.foliage_top_variation': ('Amplitude of the smooth canopy-height variation', 'm', ROWBAG),
    'sim.foliage_thickness': ('Mean wall thickness across the row', 'm', ROWBAG),
    'sim.foliage_cell': ('Size of one leaf clump', 'm', ROWBAG),
    'sim.foliage_density': ('Mean probability that a clump is present', '', ROWBAG),
    'sim.gap_rate': ('Gaps (missing plants) per metre of row', '1/m', ROWBAG),
    'sim.gap_length': ('Mean gap length', 'm', ROWBAG),
    'sim.pergola_height': ('Height of the closed overhead canopy', 'm', ROWBAG),
    'sim.terrain_roughness': ('Amplitude of ground undulation (gives pitch/roll)', 'm', ROWBAG),
    'sim.grass_patches': ('Tall-grass patches per metre of lane', '1/m', ROWBAG),
    'sim.grass_height': ('Mean blade height', 'm', ROWBAG),
    'sim.camera_xyz': ('Camera position in base_link', 'm', ROWBAG),
    'sim.camera_pitch': ('Nose down (≈ 10 deg)', 'rad', ROWBAG),
    'sim.camera_width': ('Image width of the colour/depth stream', 'px', ROWBAG),
    'sim.camera_height': ('Image height of the colour/depth stream', 'px', ROWBAG),
    'sim.camera_rate': ('Camera frame rate', 'Hz', ROWBAG),
    'sim.depth_noise': ('Depth noise std as a fraction of range at the reference range', '', ROWBAG),
    'sim.depth_dropout': ('Fraction of invalid depth pixels at the reference range', '', ROWBAG),
    'sim.lidar_xyz': ('LIDAR position in base_link', 'm', ROWBAG),
    'sim.lidar_rate': ('LIDAR revolution rate', 'Hz', ROWBAG),
    'sim.lidar_azimuth_res': ('LIDAR azimuth resolution (VLP-16 at 10 Hz)', 'deg', ROWBAG),
    'sim.lidar_noise': ('Range std (datasheet ±3 cm)', 'm', ROWBAG),
    'sim.lidar_max_range': ('LIDAR maximum range', 'm', ROWBAG),
    'sim.gps_rate': ('GPS fix rate', 'Hz', ROWBAG),
    'sim.gps_xyz': ('GPS antenna position in base_link', 'm', ROWBAG),
    'sim.gps_sigma_open': ('Horizontal std, RTK fix in the open', 'm', ROWBAG),
    'sim.gps_sigma_degraded': ('Std when the sky is mostly blocked', 'm', ROWBAG),
    'sim.gps_blocked_threshold': ('Sky fraction blocked above which the fix degrades', '', ROWBAG),
    'sim.gps_jump_rate': ('Biased jumps per second while degraded', '1/s', ROWBAG),
    'sim.gps_jump_size': ('Std of one jump of the bias', 'm', ROWBAG),
    'sim.gps_bias_tau': ('The bias decays back with this time constant', 's', ROWBAG),
    'sim.gps_dropout': ('Probability of a missing fix per degraded sample', '', ROWBAG),
    'sim.odom_rate': ('Odometry rate', 'Hz', ROWBAG),
    'sim.odom_scale_error': ('Std of the wheel-radius scale error (constant per run)', '', ROWBAG),
    'sim.odom_gyro_bias': ('Std of the initial yaw-rate bias (gives curved drift)', 'rad/s', ROWBAG),
    'sim.odom_gyro_walk': ('Random walk of the yaw-rate bias', 'rad/s/√s', ROWBAG),
    'sim.physics_rate': ('Rate of the rover physics', 'Hz', ROWBAG),
    'sim.control_rate': ("Of the driver's commands (cmd_vel)", 'Hz', ROWBAG),
    'sim.slip_sigma': ('Relative std of wheel-slip noise on v and w', '', ROWBAG),
    'sim.speed': ('Scripted driver cruise speed', 'm/s', 'thesis 6.3'),
    'sim.speed_noise': ('Std of the scripted speed', 'm/s', ROWBAG),
    'sim.lookahead': ('Pure-pursuit look-ahead distance', 'm', ROWBAG),
    'sim.offset_amplitude': ('Deliberate lateral offsets of the scripted driver', 'm', ROWBAG),
    'sim.offset_period': ('Period of the scripted lateral offsets', 's', ROWBAG),
    'sim.start_backoff': ('Distance before the row start where the rover is placed', 'm', ROWBAG),
    'sim.epoch': ('Simulated time of the first message (fixed: deterministic)', 's', ROWBAG),
    'baseline.max_depth': ('A pixel closer than this (camera z) is a near obstacle', 'm', ROWBAG),
    'baseline.min_depth': ('Closer pixels are sensor artefacts', 'm', ROWBAG),
    'baseline.min_height': ('Lower pixels are ground or grass, not crop', 'm', ROWBAG),
    'baseline.use_color': ('Also require the HSV "greenness" range below (CNN-mask stand-in)', '', ROWBAG),
    'baseline.hsv_lower': ('Lower HSV bound of the greenness mask (OpenCV)', '', ROWBAG),
    'baseline.hsv_upper': ('Upper HSV bound of the greenness mask', '', ROWBAG),
    'baseline.stride': ('Pixel subsampling of the depth image before masking', '', ROWBAG),
    'baseline.smooth_sigma': ('Gaussian smoothing of the column histogram, fraction of width', '', ROWBAG),
    'baseline.min_tolerance': ('Columns within this fraction of (max - min) above the minimum count as minimal', '', ROWBAG),
    'baseline.min_mask_fraction': ('Fewer mask pixels than this fraction → no crops seen', '', ROWBAG),
    'baseline.v_max': ("Largest forward speed (same as the NMPC in the thesis' simulations)", 'm/s', 'thesis 6.3'),
    'baseline.w_max': ('Largest turn rate', 'rad/s', ROWBAG),
    'baseline.k_v': ('Speed law v = v_max (1 - k_v e²), e the normalised column offset', '', 'SegMin [10]'),
    'baseline.k_w': ('Turn law w = -k_w sign(e) e²', '', 'SegMin [10]'),
    'baseline.empty_action': ('"stop" | "straight": command when no crops are seen', '', ROWBAG),
    'baseline.empty_grace_s': ('Drive straight on at v_max this long after crops were last seen', 's', ROWBAG),
    'replay.pipeline': ('Pipelined replay: "auto" | "on" | "off"', '', ROWBAG),
    'replay.pipeline_min_mb': ('Chunk data for "auto" to pipeline a bag', 'MB', ROWBAG),
    'replay.pipeline_min_idle_cpus': ('Idle CPUs needed for "auto" (0: no check)', '', ROWBAG),
    'replay.workers': ('Prefetch worker processes (0: the serial replay)', '', ROWBAG),
    'replay.prefetch_chunks': ('Chunks in flight per worker', '', ROWBAG),
    'replay.worker_nice': ('Niceness added to the prefetch workers', '', ROWBAG),
}


def leaf_keys(cfg: object) -> list[str]:
    """Every dotted key of a Config, in declaration order."""
    import dataclasses

    return [f"{s.name}.{f.name}" for s in dataclasses.fields(cfg) for f in dataclasses.fields(getattr(cfg, s.name))]


def describe(key: str) -> str:
    """``description [unit]`` of a key, as in the schema and the YAML comments."""
    desc, unit, _ = HELP[key]
    return f"{desc} [{unit}]" if unit else desc


def _value(v: object) -> str:
    import yaml

    text = yaml.safe_dump(v, default_flow_style=True, width=10_000).strip()
    return text[:-3].strip() if text.endswith("...") else text


def commented_yaml(cfg: object) -> str:
    """The configuration as YAML, every key with its one-line description and unit as a comment
    (loads back to the same configuration)."""
    import dataclasses

    lines = []
    for s in dataclasses.fields(cfg):
        section = getattr(cfg, s.name)
        lines.append(f"{s.name}:")
        for f in dataclasses.fields(section):
            key = f"{s.name}.{f.name}"
            lines.append(f"  {f.name}: {_value(getattr(section, f.name))}  # {describe(key)}" if key in HELP
                         else f"  {f.name}: {_value(getattr(section, f.name))}")
    return "\n".join(lines) + "\n"


def explain(key: str, cfg: object) -> str:
    """``rowbag config --explain KEY``: description, unit, default (or the given value) and source."""
    from rowbag.errors import InputError

    if key not in HELP:
        near = [k for k in HELP if key.split(".")[-1] in k][:5]
        raise InputError(f"unknown config key '{key}'" + (f" (did you mean {', '.join(near)}?)" if near else ""))
    desc, unit, source = HELP[key]
    section, name = key.split(".")
    value = _value(getattr(getattr(cfg, section), name))
    return (f"{key}: {desc}\n  unit:    {unit or '-'}\n  value:   {value}\n"
            f"  source:  {source}" + ("" if source.startswith("thesis") or source.startswith("SegMin") else " (reasons and measurements: docs/defaults.md)") + "\n")

"""The allowed range of every numeric configuration key, and the keys that must be in order.

One table, checked by ``rowbag.config.validate`` — so ``rowbag config`` and every command that
loads a configuration (file or flag overrides, ``Config.replace``) accept and reject the same
values. Ranges are interval strings: ``"(0, 1]"`` means 0 < value <= 1, ``inf`` is unbounded.
Upper bounds are sanity limits (a typo such as ``horizon: 100000000`` must not exhaust memory),
far beyond any meaningful setting. A key missing from the table has no range (free).
"""

from __future__ import annotations

import math
from typing import Any

from rowbag.errors import ConfigError

PI = "3.141592653589793"
HALF_PI = "1.5707963267948966"

RANGES: dict[str, str] = {
    # frames
    "frames.cloud_scale": "(0, 1e6]",
    "frames.max_stamp_offset": "(0, inf)",
    # rows (the crop box is also bounded in voxels: BOX_VOXELS)
    "rows.voxel_size": "(0, 10]",
    "rows.max_range": "(0, 1000]",
    "rows.max_lateral": "(0, 1000]",
    "rows.min_height": "[-100, 100]",
    "rows.crop_min_height": "[-100, 100]",
    "rows.crop_column_min_top": "[0, 100]",
    "rows.crop_column_reach": "[0, 10]",
    "rows.level_max_tilt_deg": "(0, 90)",
    "rows.track_border_memory_behind": "[0, 100]",
    "rows.track_restart_border_m": "[0, 1000]",
    "rows.track_direction_hold_m": "[0, 1000]",
    "rows.max_height": "[-100, 100]",
    "rows.min_x": "[-1000, 1000]",
    "rows.outlier_neighbors": "[1, 1000]",
    "rows.outlier_std_ratio": "(0, 1000]",
    "rows.empty_fraction": "[0, 1]",
    "rows.min_points": "[0, 1e9]",
    "rows.morph_close": "[1, 101]",
    "rows.morph_open": "[1, 101]",
    "rows.hole_min_gap": "[0, 1000]",
    "rows.hole_run_fraction": "(0, 1]",
    "rows.min_border_points": "[1, 1e6]",
    "rows.min_width": "[0, 1000]",
    "rows.width_init": "(0, 1000]",
    "rows.width_gain": "[0, 1]",
    "rows.weight_range": "[0, 1e6]",
    "rows.weight_width": "[0, 1e9]",
    "rows.fit_iterations": "[1, 100]",
    "rows.parallel_spread_deg": "[0, 90]",
    "rows.short_border_x_std": "[0, 1000]",
    "rows.safety_margin": "[0, 100]",
    "rows.max_line_angle_deg": "(0, 90]",
    "rows.max_obstacles": "[0, 10000]",
    "rows.obstacle_margin": "[0, 100]",
    "rows.path_guard_reach": "[0, 1000]",
    "rows.path_guard_half_width": "[0, 100]",
    "rows.obstacle_min_extent": "[0, 100]",
    "rows.obstacle_min_rise": "[0, 100]",
    "rows.obstacle_open": "[1, 101]",
    "rows.obstacle_ground_blind_grade": "[-1, 1]",
    "rows.obstacle_body_grow": "[0, 2]",
    "rows.obstacle_body_grow_cell": "(0, 1]",
    "rows.obstacle_body_grow_range": "(0, 1000]",
    # nmpc (horizon x obstacle slots sizes the NLP that is built before the first frame)
    "nmpc.horizon": "[2, 200]",
    "nmpc.dt": "(0, 10]",
    "nmpc.v_max": "(0, 20]",
    "nmpc.v_min": "[-20, 20]",
    "nmpc.w_max": "(0, 20]",
    "nmpc.k_lane": "[0, 1e6]",
    "nmpc.k_orientation": "[0, 1e6]",
    "nmpc.k_lin": "[0, 1e6]",
    "nmpc.k_ang": "[0, 1e6]",
    "nmpc.k_travel": "[0, 1e6]",
    "nmpc.k_heading": "[0, 1e6]",
    "nmpc.heading_cap": f"(0, {HALF_PI}]",
    "nmpc.obstacle_radius": "(0, 100]",
    "nmpc.obstacle_memory_cell": "[0, 100]",
    "nmpc.obstacle_memory_min_views": "[1, 1000]",
    "nmpc.obstacle_memory_forget_after": "[0, 1000]",
    "nmpc.guard_radius": "[0, 100]",
    "nmpc.slack_weight": "[0, 1e12]",
    "nmpc.max_obstacles": "[0, 1000]",
    "nmpc.obstacles_per_step": "[0, 100]",
    "nmpc.max_resolves": "[0, 100]",
    "nmpc.detour_trigger": "[0, 1]",
    "nmpc.detour_turn_rate": "[0, 20]",
    "nmpc.detour_margin": "[0, 100]",
    "nmpc.detour_cooldown": "[0, 1e6]",
    "nmpc.time_budget": "[0, 3600]",
    "nmpc.max_iter": "[1, 100000]",
    "nmpc.max_cpu_time": "[0, 3600]",
    "nmpc.tol": "(0, 1]",
    "nmpc.decay": "[0, 1]",
    # fallback
    "fallback.k_lin": "(0, 1000]",
    "fallback.k_ang": "(0, 1000]",
    "fallback.v_max": "(0, 20]",
    "fallback.w_max": "(0, 20]",
    "fallback.position_tolerance": "(0, 100]",
    "fallback.yaw_tolerance": f"(0, {PI}]",
    "fallback.turn_in_place": f"[0, {PI}]",
    "fallback.timeout": "(0, 1e6]",
    # targets
    "targets.min_pixels": "[1, 1e9]",
    "targets.max_depth": "(0, 1000]",
    "targets.voxel_size": "(0, 10]",
    "targets.dbscan_eps": "(0, 100]",
    "targets.dbscan_min_points": "[1, 1e6]",
    "targets.min_cluster_points": "[1, 1e9]",
    "targets.match_distance": "(0, 1000]",
    "targets.match_volume_ratio": "[1, 1e6]",
    "targets.min_box_side": "(0, 100]",
    "targets.border_margin_px": "[0, 10000]",
    "targets.max_pose_age": "(0, 3600]",
    "targets.occlusion_margin": "(0, 100]",
    "targets.occluder_min_height": "[0, 100]",
    "targets.occlusion_ring_px": "[1, 1000]",
    "targets.occlusion_min_pixels": "[1, 1e9]",
    "targets.view_memory_s": "[-1e6, 1e6]",
    # mission
    "mission.pause_s": "[0, 3600]",
    "mission.reach_offset": "[-100, 100]",
    "mission.end_of_row_distance": "(0, 1e6]",
    "mission.end_of_row_time": "(0, 1e6]",
    "mission.end_of_row_past_reach": "[-1000, 1000]",
    "mission.fallback_after_s": "[0, 3600]",
    "mission.max_heading_error_deg": "[0, 180]",
    "mission.resume_heading_error_deg": "[0, 180]",
    "mission.recovery_wait_s": "[0, 3600]",
    "mission.target_max_lateral": "(0, 1000]",
    "mission.row_heading_tau": "[-1e6, 1e6]",
    "mission.row_heading_max_spread_deg": "[0, 180]",
    "mission.row_heading_max_rate": "[0, 100]",
    "mission.goal_max_heading_error_deg": "[0, 180]",
    "mission.same_stop_distance": "[0, 1000]",
    "mission.coast_k_heading": "[0, 1000]",
    "mission.coast_w_max": "[0, 20]",
    "mission.coast_max_heading_error_deg": "[0, 180]",
    "mission.blocked_after_s": "[-1e6, 1e6]",
    "mission.blocked_speed": "[0, 20]",
    "mission.blocked_recoveries": "[0, 1000]",
    "mission.blocked_backoff": "[0, 1000]",
    "mission.blocked_clear_distance": "[0, 1e6]",
    "mission.coast_stop_distance": "[0, 1000]",
    "mission.low_confidence_max_s": "[-1, 1e6]",
    # evaluate
    "evaluate.row_width": "[0, 1000]",
    "evaluate.min_fix_status": "[-1, 2]",
    "evaluate.min_speed": "[0, 20]",
    "evaluate.speed_span": "(0, 3600]",
    "evaluate.heading_step": "(0, 1000]",
    "evaluate.max_lag": "[0, 3600]",
    "evaluate.max_align_gap": "(0, 3600]",
    "evaluate.max_fix_sigma": "[0, 1e6]",
    # sim
    "sim.origin_lat": "[-90, 90]",
    "sim.origin_lon": "[-180, 180]",
    "sim.rows": "[1, 1000]",
    "sim.row_spacing": "(0, 100]",
    "sim.pergola_row_spacing": "(0, 100]",
    "sim.row_length": "(0, 10000]",
    "sim.curve_radius": "(0, 1e6]",
    "sim.vine_spacing": "(0, 100]",
    "sim.pole_every": "[1, 10000]",
    "sim.foliage_bottom": "[0, 100]",
    "sim.foliage_top": "(0, 100]",
    "sim.foliage_cell": "(0, 10]",
    "sim.foliage_density": "[0, 1]",
    "sim.gap_rate": "[0, 100]",
    "sim.camera_width": "[8, 8192]",
    "sim.camera_height": "[8, 8192]",
    "sim.camera_rate": "(0, 1000]",
    "sim.depth_noise": "[0, 1]",
    "sim.depth_dropout": "[0, 1]",
    "sim.lidar_rate": "(0, 1000]",
    "sim.lidar_azimuth_res": "(0, 360]",
    "sim.lidar_max_range": "(0, 10000]",
    "sim.gps_rate": "(0, 1000]",
    "sim.gps_blocked_threshold": "[0, 1]",
    "sim.gps_dropout": "[0, 1]",
    "sim.odom_rate": "(0, 10000]",
    "sim.odom_attitude_bias_deg": "[0, 10]",
    "sim.odom_attitude_noise_deg": "[0, 10]",
    "sim.physics_rate": "(0, 100000]",
    "sim.control_rate": "(0, 10000]",
    "sim.speed": "[0, 20]",
    # baseline
    "baseline.max_depth": "(0, 1000]",
    "baseline.min_depth": "[0, 1000]",
    "baseline.stride": "[1, 1000]",
    "baseline.smooth_sigma": "[0, 1]",
    "baseline.min_tolerance": "[0, 1]",
    "baseline.min_mask_fraction": "[0, 1]",
    "baseline.v_max": "(0, 20]",
    "baseline.w_max": "(0, 20]",
    "baseline.empty_grace_s": "[0, 3600]",
    # replay
    "replay.pipeline_min_mb": "[0, 1e9]",
    "replay.pipeline_min_idle_cpus": "[0, 1024]",
    "replay.workers": "[0, 64]",
    "replay.prefetch_chunks": "[1, 64]",
    "replay.worker_nice": "[0, 19]",
    "replay.nmpc_compile_min_frames": "[0, 1e12]",
}

# (smaller, larger, strict): the first key's value must be below (strict) or at most the second's
ORDER: tuple[tuple[str, str, bool], ...] = (
    ("rows.min_x", "rows.max_range", True),
    ("rows.min_height", "rows.crop_min_height", False),
    ("rows.crop_min_height", "rows.max_height", True),
    ("nmpc.v_min", "nmpc.v_max", False),
    ("nmpc.guard_radius", "nmpc.obstacle_radius", False),
    ("sim.foliage_bottom", "sim.foliage_top", True),
    ("baseline.min_depth", "baseline.max_depth", True),
)

HSV_LISTS = ("targets.hsv_lower", "targets.hsv_upper", "baseline.hsv_lower", "baseline.hsv_upper")
HSV_MAX = (179, 255, 255)  # OpenCV HSV
# voxels per axis (x, y, z) the row detector's crop box may hold (rowbag.perceive.reduce._MAX_BOX)
BOX_VOXELS = (1024, 1024, 256)


def interval(text: str) -> tuple[float, bool, float, bool]:
    """'(0, 1]' → (0.0, False, 1.0, True): the bounds and whether each is included."""
    lo, hi = (float(v) for v in text[1:-1].split(","))
    return lo, text[0] == "[", hi, text[-1] == "]"


def _inside(value: float, text: str) -> bool:
    lo, lo_in, hi, hi_in = interval(text)
    return (value >= lo if lo_in else value > lo) and (value <= hi if hi_in else value < hi)


def _get(cfg: Any, key: str) -> Any:
    section, name = key.split(".")
    return getattr(getattr(cfg, section), name)


def check_ranges(cfg: Any) -> None:
    """ConfigError naming the first key (dotted) outside its range or out of order."""
    for key, text in RANGES.items():
        value = _get(cfg, key)
        if not (math.isfinite(value) and _inside(value, text)):
            raise ConfigError(f"config key '{key}' must be in {text}, got {value:g}")
    for small, large, strict in ORDER:
        a, b = _get(cfg, small), _get(cfg, large)
        if a > b or (strict and a == b):
            raise ConfigError(f"config key '{small}' ({a:g}) must be {'below' if strict else 'at most'} '{large}' ({b:g})")
    for key in HSV_LISTS:
        v = _get(cfg, key)
        if any(not 0 <= c <= m for c, m in zip(v, HSV_MAX)):
            raise ConfigError(f"config key '{key}' must be [H 0-179, S 0-255, V 0-255], got {v}")
    r = cfg.rows
    extent = (r.max_range - r.min_x, 2 * r.max_lateral, r.max_height - r.min_height)
    voxels = tuple(math.ceil(e / r.voxel_size - 1e-9) for e in extent)
    if any(n > m for n, m in zip(voxels, BOX_VOXELS)):
        raise ConfigError(f"config key 'rows.voxel_size' ({r.voxel_size:g} m) makes the crop box {' x '.join(map(str, voxels))} "
                          f"voxels, at most {' x '.join(map(str, BOX_VOXELS))}: use a larger voxel size or a smaller box")

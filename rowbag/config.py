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
    # Whether the fallback rpy above describes an optical frame; ignored when tf is present.
    cloud_scale: float = 1.0  # thesis 5.2.1 step 1: multiply cloud coordinates to get metres


@dataclass
class RowsConfig:
    """Row detection from a point cloud (thesis 5.2.1)."""

    voxel_size: float = 0.05  # m; thesis: "a specified resolution (e.g., 5 cm)"; also grid cell
    max_range: float = 5.0  # m; crop points farther than this (x) — camera depth loses precision
    max_lateral: float = 4.0  # m; crop |y| beyond this (neighbouring rows)
    min_height: float = 0.20  # m above base_link ground plane; tolerates a tilted rover
    max_height: float = 1.80  # m; "sky" crop — keeps the pergola canopy out of the grid
    min_x: float = 0.0  # m; points behind the rover are ignored
    outlier_neighbors: int = 16  # statistical outlier removal: neighbours considered
    outlier_std_ratio: float = 2.0  # ... and the std multiplier
    empty_fraction: float = 0.05  # thesis step 7: row is empty below this fraction of step 4
    min_points: int = 30  # also empty below this absolute count
    morph_close: int = 3  # closing kernel (cells) to fill gaps between foliage
    morph_open: int = 1  # opening kernel (cells) to remove isolated noise; 1 = off
    hole_min_gap: float = 0.4  # m; a gap in a single contour's y-profile this wide splits it
    min_border_points: int = 5  # thesis: "greater than a given threshold, e.g., 5" unique points
    min_width: float = 0.8  # m; "row too narrow" below this median width
    width_init: float = 2.5  # m; initial row-width estimate (Riseholme ≈ 2.5 m)
    width_gain: float = 0.1  # K in eq. 5.1
    weight_range: float = 0.3  # distance weight: w_d = 1 / (1 + weight_range * x)
    weight_width: float = 4.0  # width weight: w_w = 1 / (1 + weight_width * |w_i - ŵ|)
    safety_margin: float = 0.30  # R_m in eq. 5.4 (m)
    lane: str = "middle"  # "middle" | "right" | "left" (eq. 5.5 / 5.6)
    max_line_angle_deg: float = 55.0  # misaligned when a border is steeper than this from x
    max_obstacles: int = 50  # bound on obstacle points handed to the NMPC
    obstacle_margin: float = 0.05  # m; occupied points this far inside the lane lines are obstacles


@dataclass
class NmpcConfig:
    """NMPC (thesis 5.2.2). The thesis does not give horizon or weights; ours are documented."""

    horizon: int = 20  # steps; 20 x 0.1 s = 2 s ≈ 0.8 m at 0.4 m/s, inside the camera's range
    dt: float = 0.1  # s
    v_max: float = 0.4  # m/s; thesis 6.3 sets v_max = 0.4 in simulation
    v_min: float = 0.0  # m/s; no reversing inside a row
    w_max: float = 1.0  # rad/s
    k_lane: float = 4.0  # K_lane, eq. 5.16
    k_orientation: float = 2.0  # K_orientation, eq. 5.16
    k_lin: float = 1.0  # K_lin, diagonal of R in eq. 5.13
    k_ang: float = 0.5  # K_ang
    k_travel: float = 2.0  # K_travel, eq. 5.15
    obstacle_radius: float = 0.35  # R in eq. 5.12 (m): rover half-width plus clearance
    slack_weight: float = 1000.0  # L1 penalty on obstacle-constraint slack (keeps feasibility)
    max_iter: int = 60
    max_cpu_time: float = 0.05  # s per solve
    failure_mode: str = "decay"  # "stop" | "decay": command after a failed solve
    decay: float = 0.5  # factor applied to the previous command per failed solve
    solver: str = "ipopt"


@dataclass
class FallbackConfig:
    """Fallback controller (thesis 5.1): back to the last good lane centre, then re-align."""

    k_lin: float = 0.8
    k_ang: float = 1.5
    v_max: float = 0.2
    w_max: float = 0.6
    position_tolerance: float = 0.10  # m
    yaw_tolerance: float = 0.10  # rad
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
    max_pose_age: float = 0.2  # s; odometry must bracket the image stamp within this


@dataclass
class MissionConfig:
    """Behaviour tree and target approach (thesis 5.3, 5.4)."""

    pause_s: float = 3.0  # pause beside a reached target
    reach_offset: float = 0.0  # m; reached when x_rover >= x_target + reach_offset (row frame)
    end_of_row_distance: float = 1.5  # m travelled without a usable row → end of row
    end_of_row_time: float = 5.0  # s without a usable row → end of row
    start_on_topic: bool = False  # wait for the start topic even when the bag has none


@dataclass
class EvaluateConfig:
    lane: str = "center"  # "center" | "right" | "left"
    row_width: float = 0.0  # m; needed for right/left lanes (0 = from config rows.width_init)
    min_fix_status: int = 0  # reject fixes with status below this (-1 no fix)
    min_speed: float = 0.05  # m/s; clearance starts/ends when the rover moves faster than this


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
        else:
            kwargs[name] = _coerce(hint, value, key)
    return cls(**kwargs)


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
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{key}' must be a string")
        return value
    raise ConfigError(f"config key '{key}' has an unsupported type")  # pragma: no cover


_CHOICES = {
    ("rows", "lane"): ["middle", "right", "left"],
    ("nmpc", "failure_mode"): ["stop", "decay"],
    ("nmpc", "solver"): ["ipopt", "sqpmethod"],
    ("evaluate", "lane"): ["center", "right", "left"],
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

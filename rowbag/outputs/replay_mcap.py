"""``replay.mcap``: rowbag's outputs as ROS 2 messages on the recorded time line, to open alone
or overlay on the original bag in Foxglove / RViz. Lines, obstacles and the predicted path are in
the rover frame (``base_link``) at the cloud stamp; targets in the odometry frame. ``/tf`` carries
odom → base_link from the odometry pose of each frame, ``/tf_static`` base_link → the sensor
frame that was used, so the file needs no other bag to be shown; ``/rowbag/mission_state``
(std_msgs/String) the behaviour tree's state whenever it changes."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from rowbag.io import messages as m
from rowbag.io.mcap_writer import McapWriter

TOPIC_CMD = "/rowbag/cmd_vel"
TOPIC_ROWS = "/rowbag/rows"
TOPIC_OBSTACLES = "/rowbag/obstacles"
TOPIC_PATH = "/rowbag/nmpc/predicted"
TOPIC_TARGETS = "/rowbag/targets"
TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_MISSION_STATE = "/rowbag/mission_state"
STRING = "std_msgs/msg/String"

_LINE = m.MARKER_TYPES["line_strip"]
_COLORS = {"left": (0.1, 0.4, 1.0, 1.0), "right": (1.0, 0.3, 0.1, 1.0),
           "lane_left": (0.4, 0.8, 1.0, 1.0), "lane_right": (1.0, 0.7, 0.3, 1.0)}


def line_points(line: Any, x_max: float, n: int = 2) -> np.ndarray:
    """(n, 2) points of ``y = a x + b`` for x in [0, x_max]."""
    x = np.linspace(0.0, x_max, n)
    return np.column_stack([x, line.a * x + line.b])


class ReplayMcapWriter:
    def __init__(self, path: str | Path, base_frame: str = "base_link", odom_frame: str = "odom",
                 line_length: float = 5.0) -> None:
        self._w = McapWriter(path)
        self.base_frame = base_frame
        self.odom_frame = odom_frame
        self.line_length = line_length
        self._targets: dict[int, tuple[float, float, float]] = {}
        self._static_frames: set[str] = set()
        self._state: str | None = None

    def write_frame(self, result: Any, log_time: float, events: list[Any] | None = None, pose: Any = None,
                    sensor_to_base: np.ndarray | None = None, sensor_frame: str = "") -> None:
        """The frame's command, lines, obstacles, predicted path; targets when ``events`` (default:
        the frame's own) carry a new or moved target; the odometry ``pose`` (Pose2D) as /tf, the
        sensor mounting (4x4 ``sensor_to_base``) of a new ``sensor_frame`` as /tf_static, the
        mission state when it changed."""
        st = float(result.stamp)
        self._write_transforms(st, log_time, pose, sensor_to_base, sensor_frame)
        state = getattr(result, "mission_state", None)
        if state is not None and state != self._state:
            self._state = state
            self._w.write(TOPIC_MISSION_STATE, STRING, _string(str(state)), log_time)
        self._w.write(TOPIC_CMD, m.TWIST_STAMPED, m.twist_stamped(st, self.base_frame, result.command.v, result.command.w), log_time)
        markers = []
        for i, name in enumerate(("left", "right", "lane_left", "lane_right")):
            line = getattr(result.row, name)
            if line is None:  # delete a stale line when the border is not seen in this frame
                markers.append(m.marker(st, self.base_frame, name, i, _LINE, action=m.MARKER_DELETE))
            else:
                markers.append(m.marker(st, self.base_frame, name, i, _LINE, line_points(line, self.line_length),
                                        scale=(0.03, 0.03, 0.03), rgba=_COLORS[name]))
        markers.append(self._confidence_marker(st, result.row))
        self._w.write(TOPIC_ROWS, m.MARKER_ARRAY, m.marker_array(markers), log_time)
        obs = np.asarray(result.row.obstacles, np.float64).reshape(-1, 2)
        # the path guard's points (what stops a coast or the fallback), smaller, in orange
        path = np.asarray(getattr(result.row, "path_obstacles", np.zeros((0, 2))), np.float64).reshape(-1, 2)
        self._w.write(TOPIC_OBSTACLES, m.MARKER_ARRAY, m.marker_array([
            m.marker(st, self.base_frame, "obstacles", 0, m.MARKER_TYPES["sphere_list"], obs,
                     scale=(0.08, 0.08, 0.08), rgba=(1.0, 0.0, 0.0, 1.0)),
            m.marker(st, self.base_frame, "path_obstacles", 0, m.MARKER_TYPES["sphere_list"], path,
                     scale=(0.05, 0.05, 0.05), rgba=(1.0, 0.55, 0.0, 1.0))]), log_time)
        pred = np.asarray(result.control.predicted, np.float64).reshape(-1, 3)
        self._w.write(TOPIC_PATH, m.PATH, m.path(st, self.base_frame, pred), log_time)
        changed = False
        for ev in (result.events if events is None else events):
            tid, pos = target_of(ev)
            if tid is not None and pos is not None:
                changed |= self._targets.get(tid) != pos
                self._targets[tid] = pos
        if changed:
            self._write_targets(st, log_time)

    def _confidence_marker(self, stamp: float, row: Any) -> Any:
        """A text above the rover: row status, tracking confidence and the reason when low."""
        conf = float(getattr(row, "confidence", float("nan")))
        text = str(getattr(row.status, "value", row.status))
        if conf == conf:  # not NaN
            text += f" {conf:.2f}"
        if getattr(row, "reason", ""):
            text += f": {row.reason}"
        ok = not getattr(row, "low_confidence", False)
        return m.marker(stamp, self.base_frame, "row_confidence", 0, m.MARKER_TYPES["text"], pose=(0.0, 0.0, 0.0),
                        scale=(0.15, 0.15, 0.15), rgba=(0.2, 0.9, 0.2, 1.0) if ok else (1.0, 0.6, 0.0, 1.0), text=text)
    def _write_transforms(self, stamp: float, log_time: float, pose: Any, sensor_to_base: np.ndarray | None,
                          sensor_frame: str) -> None:
        from rowbag.geometry import matrix_quaternion
        from rowbag.types import Transform

        if sensor_to_base is not None and sensor_frame and sensor_frame != self.base_frame and sensor_frame not in self._static_frames:
            self._static_frames.add(sensor_frame)
            m4 = np.asarray(sensor_to_base, float)
            q = matrix_quaternion(m4[:3, :3])
            tf = Transform(self.base_frame, sensor_frame, tuple(map(float, m4[:3, 3])), tuple(map(float, q)), stamp, static=True)
            self._w.write(TOPIC_TF_STATIC, m.TF_MESSAGE, m.tf_message([tf]), log_time)
        if pose is not None:
            half = 0.5 * float(pose.yaw)
            tf = Transform(self.odom_frame, self.base_frame, (float(pose.x), float(pose.y), 0.0),
                           (0.0, 0.0, math.sin(half), math.cos(half)), stamp)
            self._w.write(TOPIC_TF, m.TF_MESSAGE, m.tf_message([tf]), log_time)

    def _write_targets(self, stamp: float, log_time: float) -> None:
        markers = []
        for tid, (x, y, z) in sorted(self._targets.items()):
            markers.append(m.marker(stamp, self.odom_frame, "targets", tid, m.MARKER_TYPES["sphere"],
                                    pose=(x, y, 0.0), scale=(0.3, 0.3, 0.3), rgba=(1.0, 0.6, 0.0, 0.9)))
            markers.append(m.marker(stamp, self.odom_frame, "target_labels", tid, m.MARKER_TYPES["text"],
                                    pose=(x, y, 0.0), scale=(0.2, 0.2, 0.2), text=f"target {tid}"))
        self._w.write(TOPIC_TARGETS, m.MARKER_ARRAY, m.marker_array(markers), log_time)

    def close(self) -> None:
        self._w.close()

    def __enter__(self) -> ReplayMcapWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _string(text: str) -> Any:
    from rowbag.io.typestore import ros2_store

    return ros2_store().types[STRING](data=text)


def target_of(event: Any) -> tuple[int | None, tuple[float, float, float] | None]:
    """Target id and odometry-frame position carried by a target event, if any."""
    data = getattr(event, "data", {}) or {}
    if not str(getattr(event, "kind", "")).startswith("target"):
        return None, None
    tid = data.get("id", data.get("target_id"))
    pos = data.get("position_odom", data.get("position"))
    if tid is None or pos is None or len(pos) < 2:
        return None, None
    p = [float(v) for v in pos] + [0.0] * (3 - len(pos))
    return int(tid), (p[0], p[1], p[2])

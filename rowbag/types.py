"""Plain typed values that flow between the pipeline stages.

decode (rowbag.io) → perceive (rowbag.perceive) → control (rowbag.control) → mission
(rowbag.mission) → outputs (rowbag.outputs). Every stage consumes and produces these types only;
none of them knows about bags, ROS or files.

Conventions
- Times are float seconds (``stamp``): the message header stamp when there is one, else log time.
- The rover frame ("base_link") has x forward, y left, z up (REP 103).
- A line is ``y = a * x + b`` in the rover frame (thesis 5.2.1).
- Quaternions are (x, y, z, w) as in ROS messages, unless a name says otherwise.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

# --------------------------------------------------------------------------------------- decode


@dataclass(frozen=True)
class Cloud:
    """A decoded point cloud: finite points only, float32, in the message's frame."""

    stamp: float
    frame_id: str
    xyz: np.ndarray  # (N, 3) float32
    rgb: np.ndarray | None = None  # (N, 3) uint8
    intensity: np.ndarray | None = None  # (N,) float32


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    frame_id: str = ""


@dataclass(frozen=True)
class ColorImage:
    stamp: float
    frame_id: str
    rgb: np.ndarray  # (H, W, 3) uint8, RGB order


@dataclass(frozen=True)
class DepthImage:
    stamp: float
    frame_id: str
    depth_m: np.ndarray  # (H, W) float32 metres, NaN where invalid


@dataclass(frozen=True)
class GpsFix:
    stamp: float
    latitude: float
    longitude: float
    altitude: float
    status: int  # sensor_msgs/NavSatStatus: -1 no fix, 0 fix, 1 SBAS, 2 GBAS (RTK)
    covariance: tuple[float, ...] = ()  # 9 values row-major, or empty when unknown

    @property
    def has_fix(self) -> bool:
        return self.status >= 0


@dataclass(frozen=True)
class Pose2D:
    """Planar pose of base_link in a fixed frame (odometry or world)."""

    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class Odometry:
    stamp: float
    frame_id: str
    child_frame_id: str
    pose: Pose2D
    v: float  # body-frame forward velocity (twist.linear.x)
    w: float  # yaw rate (twist.angular.z)
    roll: float = 0.0  # rad, from the orientation (0 when the odometry is planar)
    pitch: float = 0.0  # rad (ROS: > 0 nose down)


@dataclass(frozen=True)
class Twist:
    """A velocity command (v forward m/s, w yaw rate rad/s) with its stamp."""

    stamp: float
    v: float
    w: float


@dataclass(frozen=True)
class Transform:
    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]  # x, y, z, w
    stamp: float = 0.0
    static: bool = False

    def matrix(self) -> np.ndarray:
        """4x4 homogeneous matrix mapping child-frame points into the parent frame."""
        x, y, z, w = self.rotation
        n = x * x + y * y + z * z + w * w
        s = 0.0 if n == 0.0 else 2.0 / n
        m = np.eye(4)
        m[:3, :3] = [
            [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
            [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
            [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
        ]
        m[:3, 3] = self.translation
        return m


# -------------------------------------------------------------------------------------- perceive


@dataclass(frozen=True)
class Line:
    """y = a x + b in the rover frame."""

    a: float
    b: float

    def y(self, x: np.ndarray | float) -> np.ndarray | float:
        return self.a * x + self.b


class RowStatus(str, enum.Enum):
    OK = "ok"  # both borders seen
    ONE_SIDE = "one_side"  # one border seen, the other placed at the tracked width (eq. 5.2/5.3)
    EMPTY = "empty"  # too few points left after cropping (thesis step 7): end of row / open field
    TOO_NARROW = "too_narrow"  # median width below the threshold
    MISALIGNED = "misaligned"  # a line too perpendicular to the direction of motion → fallback
    NO_DATA = "no_data"  # no usable border at all (e.g. cloud empty before reduction)
    NO_ROW = "no_row"  # points in view, but no border forms a row line (the reason says why)
    PREDICTED = "predicted"  # no border accepted this frame: the tracked lines, carried forward

    @property
    def usable(self) -> bool:
        """Lines can be handed to the NMPC."""
        return self in (RowStatus.OK, RowStatus.ONE_SIDE, RowStatus.PREDICTED)


@dataclass
class RowDebug:
    """Intermediate products of one row-detection call, only filled when requested."""

    kept_points: np.ndarray | None = None  # (N, 3) rover frame after crop + outlier removal
    grid: np.ndarray | None = None  # (H, W) uint8 occupancy after shadowing + morphology
    grid_origin: tuple[float, float] = (0.0, 0.0)  # rover-frame (x, y) of cell (0, 0) corner
    grid_resolution: float = 0.05
    contours: list[np.ndarray] = field(default_factory=list)  # each (K, 2) rover-frame x, y
    left_border: np.ndarray | None = None  # (K, 2) rover-frame border points facing the lane
    right_border: np.ndarray | None = None
    step_ms: dict[str, float] = field(default_factory=dict)  # per-step timing


@dataclass(frozen=True)
class ObstacleView:
    """Where this frame's obstacle test looked (rover frame), on a grid of ``cell`` metre squares
    from (``x0``, ``y0``): ``seen``, the sensor returned points there (a body there would have
    been seen); ``free``, it saw the ground there and nothing standing on it. Places outside
    ``seen`` give no evidence."""

    x0: float
    y0: float
    cell: float
    seen: np.ndarray  # (nx, ny) bool
    free: np.ndarray  # (nx, ny) bool, a subset of seen

    def _lookup(self, grid: np.ndarray, xy: np.ndarray) -> np.ndarray:
        nx, ny = grid.shape
        i = np.floor((xy[:, 0] - self.x0) / self.cell).astype(np.int64)
        j = np.floor((xy[:, 1] - self.y0) / self.cell).astype(np.int64)
        ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        out = np.zeros(len(xy), bool)
        out[ok] = grid[i[ok], j[ok]]
        return out

    def covers(self, xy: np.ndarray) -> np.ndarray:
        """(K,) bool: the points ``xy (K, 2)`` lie in a seen cell."""
        return self._lookup(self.seen, xy)

    def shows_free(self, xy: np.ndarray) -> np.ndarray:
        """(K,) bool: the points ``xy (K, 2)`` lie in a cell seen free (ground, nothing on it)."""
        return self._lookup(self.free, xy)


@dataclass
class RowResult:
    stamp: float
    status: RowStatus
    left: Line | None = None  # fitted left border
    right: Line | None = None  # fitted right border
    lane_left: Line | None = None  # after safety margin and lane choice: what the NMPC gets
    lane_right: Line | None = None
    width: float = float("nan")  # tracked row width estimate (m)
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    # solid points on the rover's straight path (rows.path_guard_reach), lines or not: what stops a
    # coast or the fallback, whose motion does not follow the lane lines
    path_obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    n_points: int = 0  # points kept after reduction
    debug: RowDebug | None = None
    confidence: float = float("nan")  # row tracking: 0..1 from the tracked lines' uncertainty (NaN: tracking off)
    reason: str = ""  # why borders were rejected or the confidence is low ("" when all is well)
    low_confidence: bool = False  # tracked lines below rows.min_confidence (mission.low_confidence applies)
    # the row direction alone below rows.min_confidence (a one-sided view knows the direction but
    # not the lane centre): such lines may not start the mission or fix its row frame
    low_direction_confidence: bool = False
    view: ObstacleView | None = None  # where the low-obstacle test looked (None: no negative evidence)
    # farthest x (rover frame) of the border points this frame's lines were measured from (NaN:
    # none measured): how far ahead the row was seen (mission end-of-row test)
    reach: float = float("nan")

    @property
    def has_lanes(self) -> bool:
        """Usable status with both lane lines: what the NMPC can drive on."""
        return self.status.usable and self.lane_left is not None and self.lane_right is not None


# --------------------------------------------------------------------------------------- control


class SolveStatus(str, enum.Enum):
    OK = "ok"
    MAX_ITER = "max_iter"  # iteration / time cap hit, best iterate used
    FAILED = "failed"  # solver failed or infeasible → safe command
    BAD_INPUT = "bad_input"  # NaN / missing lines → safe command


@dataclass
class ControlResult:
    v: float
    w: float
    status: SolveStatus
    iterations: int = 0
    solve_ms: float = 0.0
    objective: float = float("nan")
    predicted: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (N+1, 3) x, y, yaw
    controls: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (N, 2) v, w
    source: str = "nmpc"  # "nmpc" | "fallback" | "pause" | "idle" | "safe"


# --------------------------------------------------------------------------------------- mission


@dataclass(frozen=True)
class TargetDetection:
    """The closest target cluster in one RGB-D frame."""

    stamp: float
    position_rover: tuple[float, float, float]  # bounding-box centre in base_link
    position_odom: tuple[float, float, float]  # centroid in the odometry frame at image time
    extent: tuple[float, float, float]  # axis-aligned bounding box size (m)
    n_points: int
    truncated: bool = False  # cut off (beyond max depth or occluded): extent is a lower bound


@dataclass
class Target:
    id: int
    position_odom: tuple[float, float, float]
    extent: tuple[float, float, float]
    first_seen: float
    last_seen: float
    n_views: int = 1
    approached: bool = False


@dataclass(frozen=True)
class MissionEvent:
    stamp: float
    kind: str  # start, target_detected, target_reached, pause_start, pause_end, fallback_start,
    # fallback_end, end_of_row, cancel, failure, target_skipped
    data: dict = field(default_factory=dict)

"""The mission behaviour tree of thesis Fig. 5.3 (py_trees).

    Root (Parallel)
    ├── Topics2BB            inputs of this frame → blackboard; row frame (heading follows the
    │                        rows seen, rate-limited), lane-centre goal candidate, "rows absent
    │                        since" / "no drivable lines since" bookkeeping
    └── Tasks (Sequence, memory)
        ├── Start?           waits (v = w = 0) for the start topic or the first usable, confident frame
        ├── FailureIsSuccess
        │   └── Move or be cancelled (Selector, no memory)
        │       ├── Cancel?  SUCCESS once the cancel variable is set (pre-empts Navigate?)
        │       └── Navigate? (Selector, no memory)
        │           ├── End of row?    SUCCESS when rows were absent for a distance or a time
        │           ├── SuccessIsFailure   ← the decorator that resumes the row after a target
        │           │   └── Target (Sequence, memory): select → approach → pause → mark done
        │           │       (select skips a target where the rover already stopped: one stop per box)
        │           ├── Row navigation     NMPC on the lane lines (coasts along the row heading
        │           │                      while rows are absent, holds still during a short
        │           │                      misaligned blip or a short run of lines the NMPC rejects);
        │           │                      FAILURE once it stood still for mission.blocked_after_s
        │           └── Fallback           FallbackController to the last lane centre the NMPC
        │                                  accepted (rows unusable, or rejected, for too long); after
        │                                  a standstill ("blocked") back off to the lane centre
        │                                  behind, the whole row gap in a side lane; repeated
        │                                  blocks fail
        └── Idle             v = w = 0 forever; state "idle" | "cancelled" | "failed"

One ``Mission.tick(MissionInput)`` per point-cloud frame. The command of the frame is the one the
active leaf produced (``MissionOutput.control``). The controllers are injected, so the tree runs
with the real NMPC / fallback or with test doubles.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
import weakref
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import py_trees
from py_trees.common import Access, ParallelPolicy, Status

from rowbag.config import MissionConfig
from rowbag.errors import ConfigError
from rowbag.control.fallback import lane_centre_pose
from rowbag.mission.approach import RowFrame, coast_command, lanes_agree, row_gap_lanes, row_heading
from rowbag.mission.events import EventLog
from rowbag.mission.tracker import TargetTracker
from rowbag.types import ControlResult, Line, Pose2D, RowResult, RowStatus, SolveStatus, Target

# Row statuses meaning "no row in view" (end of row / open field / no data): the rover coasts
# straight and the end-of-row counters run. The others (misaligned, too narrow) trigger fallback.
ABSENT = frozenset({RowStatus.EMPTY, RowStatus.NO_DATA, RowStatus.NO_ROW})


class RowController(Protocol):
    def solve(
        self, lane_left: Line, lane_right: Line, obstacles: np.ndarray, last_cmd: tuple[float, float],
        pose: Pose2D | None = None,
    ) -> ControlResult: ...

    def free_distance(self, pose: Pose2D | None, seen: np.ndarray | None = None) -> float:
        """Free straight-ahead distance before a remembered obstacle (needs ``pose``) or one of
        the points ``seen`` this frame (rover frame; inf: none)."""
        ...

    def reset(self, keep_obstacles: bool = False) -> None:
        """Forget the warm start; and the remembered obstacle points unless ``keep_obstacles``."""
        ...


class RecoveryController(Protocol):
    @property
    def failed(self) -> bool: ...

    def start(self, goal: Pose2D, now: Pose2D, stamp: float | None = None) -> None: ...

    def step(self, now: Pose2D, stamp: float | None = None) -> tuple[float, float, bool]: ...

    def cancel(self) -> None: ...


@dataclass(frozen=True)
class MissionInput:
    """What one frame brings to the tree."""

    stamp: float
    row: RowResult
    pose: Pose2D | None  # odometry pose at the frame's stamp (interpolated), None if unknown


@dataclass
class MissionOutput:
    control: ControlResult
    state: str
    control_ms: float = 0.0  # wall time spent in the controllers this tick


def check_config(cfg: MissionConfig) -> None:
    """Raise ConfigError for mission parameters outside their meaningful range."""
    for name in ("coast_k_heading", "coast_w_max", "row_heading_max_rate", "fallback_after_s", "blocked_speed",
                 "blocked_recoveries", "blocked_backoff", "blocked_clear_distance"):
        if getattr(cfg, name) < 0:
            raise ConfigError(f"config key 'mission.{name}' must be >= 0, got {getattr(cfg, name)}")
    for name in ("max_heading_error_deg", "resume_heading_error_deg", "goal_max_heading_error_deg", "coast_max_heading_error_deg"):
        if not 0 <= getattr(cfg, name) <= 180:
            raise ConfigError(f"config key 'mission.{name}' must be within 0-180 deg, got {getattr(cfg, name)}")


def backed_off(goal: Pose2D, distance: float) -> Pose2D:
    """``goal`` moved ``distance`` metres back along its own heading."""
    return Pose2D(goal.x - distance * math.cos(goal.yaw), goal.y - distance * math.sin(goal.yaw), goal.yaw)


def heading_gain(dt: float, tau: float) -> float:
    """First-order filter gain for a step of ``dt`` s with time constant ``tau`` (0 if tau <= 0)."""
    return 1.0 - math.exp(-max(dt, 0.0) / tau) if tau > 0 else 0.0


def command(v: float, w: float, source: str) -> ControlResult:
    """A fixed command not produced by a solver (pause, idle, coast, fallback)."""
    return ControlResult(v=float(v), w=float(w), status=SolveStatus.OK, source=source)


@dataclass
class _Memory:
    """Frame-to-frame state shared by the leaves (services and bookkeeping, not topic data)."""

    cfg: MissionConfig
    nmpc: RowController
    fallback: RecoveryController
    tracker: TargetTracker
    events: EventLog
    wait_for_start: bool
    started: bool = False
    row_frame: RowFrame | None = None
    last_good_goal: Pose2D | None = None  # lane centre of the last lines the NMPC accepted (odometry)
    frame_goal: Pose2D | None = None  # lane centre of this frame's lines, adopted once the NMPC accepts them
    drive_decided: bool = False  # drive_row's decision is made once per frame (reset by Topics2BB) ...
    drive_result: ControlResult | None = None  # ... this one (None → fallback)
    absent_since: float | None = None  # stamp of the first frame of the current absent run
    absent_distance: float = 0.0  # path length travelled since then
    absent_last_pose: Pose2D | None = None
    # end-of-row distance of the current absent run: end_of_row_distance, or more when the rows
    # dropped out short of row_reach (mission.end_of_row_past_reach)
    absent_needed: float = 0.0
    row_reach: float | None = None  # along-row position (row frame) of the farthest row point seen
    # first frame of the current run without drivable lines: rows misaligned / too narrow / facing
    # away, or lines the NMPC rejects (bad_input); ended by lines the NMPC accepts or absent rows
    unusable_since: float | None = None
    low_s: float = 0.0  # time driven on low-confidence lines since the last confident ones (s)
    absent: bool = False  # no row this frame: an absent status, or doubtful lines (see _confidence_verdict)
    lost_reason: str = ""  # set when low-confidence lines lasted too long: the mission fails
    last_stamp: float | None = None  # previous frame's stamp (row-heading filter)
    row_ok: bool = False  # this frame's lane lines can be driven on (usable, heading along the row)
    nmpc_stale: bool = False  # another branch commanded since the last NMPC solve → reset it
    last_cmd: tuple[float, float] = (0.0, 0.0)
    last_source: str = ""  # source of the last frame's command ("fallback": recovering)
    last_row_v: float = 0.0  # last NMPC forward speed, used to coast through absent frames
    target_id: int | None = None  # the target the target branch is working on
    outcome: str = ""  # "end_of_row" | "cancelled" | "failed"
    still_s: float = 0.0  # standing still in row navigation, summed over the current run (s)
    still_stamp: float | None = None  # last frame counted into still_s (None: the run is paused or over)
    blocked: bool = False  # a standstill was declared: the fallback runs until its manoeuvre ends
    blocked_count: int = 0  # blocks since the rover last travelled blocked_clear_distance
    blocked_pose: Pose2D | None = None  # where the last block was declared
    full_row_pose: Pose2D | None = None  # a side lane was blocked here: drive the whole row gap
    blocked_goal: Pose2D | None = None  # the fallback's goal after a block (backed off); None: fail
    blocked_reason: str = ""  # why a block fails the mission
    control_ms: float = 0.0
    output: MissionOutput | None = None

    def set_output(self, control: ControlResult, state: str) -> None:
        self.output = MissionOutput(control, state)
        self.last_cmd = (control.v, control.w)
        self.last_source = control.source
        if control.source in ("pause", "fallback", "idle"):
            self.nmpc_stale = True

    def track_standstill(self, stamp: float, pose: Pose2D | None) -> None:
        """After a tick: extend or end the current standstill run (see MissionConfig.blocked_after_s)."""
        out, cfg = self.output, self.cfg
        if out is None or out.state == "fallback":
            self.still_stamp = None  # fallback frames neither count nor end a run: it pauses
            return
        if out.state in ("navigating", "approaching") and abs(out.control.v) < cfg.blocked_speed:
            if self.still_stamp is not None:
                self.still_s += stamp - self.still_stamp
            self.still_stamp = stamp
        else:
            self.still_s, self.still_stamp = 0.0, None
        if pose is not None and self.blocked_pose is not None and math.hypot(
            pose.x - self.blocked_pose.x, pose.y - self.blocked_pose.y
        ) >= cfg.blocked_clear_distance:
            self.blocked_count, self.blocked_pose, self.full_row_pose = 0, None, None

    def check_blocked(self, stamp: float, row: RowResult, pose: Pose2D | None) -> bool:
        """True while a standstill hands the rover to the fallback. Declares one (event
        ``blocked``) once the current run lasts ``blocked_after_s``: the fallback backs off to
        the lane centre ``blocked_backoff`` behind the rover; in a side lane to the centre of
        the whole row gap, whose lines the NMPC then drives (``row_lanes``) until
        ``blocked_clear_distance`` of travel, so it may pass what blocks its half of the gap.
        Without drivable lines this frame, or after ``blocked_recoveries`` such fallbacks, the
        mission fails (``blocked_goal`` None)."""
        cfg = self.cfg
        if self.blocked:
            return True
        if cfg.blocked_after_s <= 0 or self.still_s < cfg.blocked_after_s - 1e-9:
            return False
        still_s = round(self.still_s, 6)
        self.still_s, self.still_stamp = 0.0, None
        self.blocked, self.blocked_count = True, self.blocked_count + 1
        if self.blocked_pose is None:
            self.blocked_pose = pose
        lines_ok = pose is not None and self.row_ok  # this frame's lines are drivable
        self.blocked_goal, recovery = None, "failure"
        if self.blocked_count > cfg.blocked_recoveries:
            self.blocked_reason = f"standing still {self.blocked_count} times within {cfg.blocked_clear_distance} m"
        elif not lines_ok:  # e.g. a coast / hold livelock: no lane centre to back off to, no blind moves
            self.blocked_reason = "standing still without drivable lane lines"
        else:
            recovery = "fallback"
            if self._side_lane(row):
                self.full_row_pose, recovery = pose, "full_row"
            self.blocked_goal = backed_off(lane_centre_pose(*self.row_lanes(row), pose), cfg.blocked_backoff)
        self.events.emit(stamp, "blocked", still_s=still_s, count=self.blocked_count, recovery=recovery)
        return True

    @staticmethod
    def _side_lane(row: RowResult) -> bool:
        """The lane lines are a side lane of the row gap (rows.lane right / left)."""
        if not row.has_lanes or row.left is None or row.right is None:
            return False
        wide_left, wide_right = row_gap_lanes(row.left, row.right, row.lane_left, row.lane_right)
        return abs(wide_left.b - row.lane_left.b) > 0.01 or abs(wide_right.b - row.lane_right.b) > 0.01

    def row_lanes(self, row: RowResult) -> tuple[Line, Line]:
        """The lane lines to drive: the row's, or the whole row gap after a side lane was blocked."""
        if self.full_row_pose is not None and row.left is not None and row.right is not None:
            return row_gap_lanes(row.left, row.right, row.lane_left, row.lane_right)
        return row.lane_left, row.lane_right

    def trusted(self, row: RowResult, whole: bool = False) -> bool:
        """The row's lines may start the mission and fix the row frame: their direction is not
        below rows.min_confidence (a one-sided view knows the direction, not the lane centre);
        ``whole``: the lines as a whole are not (a lane centre, the fallback's goal). Always with
        mission.low_confidence "coast", which takes such lines as measured. A first fit from one
        or two trunks must not set the row direction for the whole row."""
        low = row.low_confidence if whole else row.low_direction_confidence
        return not low or self.cfg.low_confidence == "coast"

    def heading_ok(self, pose: Pose2D | None) -> bool:
        """The rover faces along the row frame (always true before the frame is fixed); during a
        fallback, within the tighter ``resume_heading_error_deg`` (hysteresis: no handing back
        to the NMPC at the edge of the limit, only to be turned away again)."""
        if self.row_frame is None or pose is None:
            return True
        err = math.remainder(pose.yaw - self.row_frame.heading, 2.0 * math.pi)
        limit = self.cfg.resume_heading_error_deg if self.last_source == "fallback" else self.cfg.max_heading_error_deg
        return abs(err) <= math.radians(min(limit, self.cfg.max_heading_error_deg))

    def target(self, target_id: int | None) -> Target | None:
        return next((t for t in self.tracker.targets if t.id == target_id), None)


class _Leaf(py_trees.behaviour.Behaviour):
    """A behaviour with the mission memory and read/write access to the frame's blackboard."""

    KEYS = ("stamp", "row", "pose", "start", "cancel")

    def __init__(self, name: str, mem: _Memory, namespace: str) -> None:
        super().__init__(name)
        self.mem = mem
        self.bb = self.attach_blackboard_client(name=name, namespace=namespace)
        for key in self.KEYS:
            self.bb.register_key(key, access=Access.WRITE)

    def drive_row(self) -> ControlResult | None:
        """This frame's row command, decided once per frame (Approach and Row navigation share it)."""
        if not self.mem.drive_decided:
            self.mem.drive_result = self._drive_row()
            self.mem.drive_decided = True
        return self.mem.drive_result

    def _drive_row(self) -> ControlResult | None:
        """NMPC on usable lane lines; coast along the row heading while rows are absent (hold still
        before a lane centre was seen); hold still during a short misaligned / too-narrow blip, or
        keep the NMPC's safe command during a short run of lines it rejects (bad_input); None
        (→ fallback) when either lasts ``mission.fallback_after_s``."""
        row: RowResult = self.bb.row
        mem, stamp = self.mem, self.bb.stamp
        if mem.lost_reason or mem.check_blocked(stamp, row, self.bb.pose):
            return None  # a standstill or lost lines: the fallback branch takes over (or fails)
        if mem.row_ok:
            if mem.nmpc_stale:  # the plan is stale; the remembered obstacles (odometry frame) are not
                mem.nmpc.reset(keep_obstacles=True)
                mem.nmpc_stale = False
            t0 = time.perf_counter()
            # the odometry pose lets the NMPC remember obstacle points the sensor stops seeing close in;
            # the view lets it forget those whose place the sensor sees free again
            result = mem.nmpc.solve(*mem.row_lanes(row), row.obstacles, mem.last_cmd, pose=self.bb.pose,
                                     view=row.view)
            mem.control_ms += (time.perf_counter() - t0) * 1e3
            if result.status != SolveStatus.BAD_INPUT:
                mem.unusable_since = None
                if mem.frame_goal is not None and mem.trusted(row, whole=True):
                    mem.last_good_goal = mem.frame_goal
            elif mem.unusable_since is None:
                mem.unusable_since = stamp
            if mem.unusable_since is not None and stamp - mem.unusable_since >= mem.cfg.fallback_after_s:
                return None
            if row.low_confidence and mem.cfg.low_confidence == "slow" and result.v > mem.cfg.low_confidence_v:
                result = dataclasses.replace(result, v=mem.cfg.low_confidence_v)
            mem.last_row_v = result.v
            return result
        if mem.absent and (mem.last_good_goal is not None or mem.row_frame is not None):
            # the row frame's heading is known even when no lane centre was confident yet (a
            # camera at a row entrance sees more of the row from inside it)
            return self._coast()
        if mem.absent:
            # no row direction yet (started by the start topic on doubtful lines): nothing to
            # coast along, so wait for the rows; the end-of-row counters run meanwhile
            return command(0.0, 0.0, "hold")
        if mem.unusable_since is not None and stamp - mem.unusable_since < mem.cfg.fallback_after_s:
            return command(0.0, 0.0, "hold")
        return None

    def _coast(self) -> ControlResult:
        """Drive on at the last NMPC speed along the row frame's heading (bounded yaw-rate
        correction, turning on the spot first when far off it); straight on without a frame.
        Stop when a remembered obstacle point (close in, a camera loses both the rows and the
        obstacle in front of it) or one of this frame's path-guard points (rows.path_guard_reach)
        lies within ``coast_stop_distance`` ahead."""
        mem, pose, cfg = self.mem, self.bb.pose, self.mem.cfg
        if mem.nmpc.free_distance(pose, self.bb.row.path_obstacles) < cfg.coast_stop_distance:
            return command(0.0, 0.0, "coast")
        if mem.row_frame is None or pose is None:
            return command(mem.last_row_v, 0.0, "coast")
        v, w = coast_command(
            mem.last_row_v, pose.yaw, mem.row_frame.heading, cfg.coast_k_heading, cfg.coast_w_max,
            math.radians(cfg.coast_max_heading_error_deg),
        )
        return command(v, w, "coast")


class Topics2BB(_Leaf):
    """Writes the frame's inputs to the blackboard and keeps the row bookkeeping."""

    def __init__(self, name: str, mem: _Memory, namespace: str) -> None:
        super().__init__(name, mem, namespace)
        self.pending: MissionInput | None = None
        self.bb.start = False
        self.bb.cancel = False

    def update(self) -> Status:
        inp, mem = self.pending, self.mem
        if inp is None:
            raise RuntimeError("Topics2BB ticked outside Mission.tick")
        self.bb.stamp, self.bb.row, self.bb.pose = inp.stamp, inp.row, inp.pose
        row, pose = inp.row, inp.pose
        verdict = self._confidence_verdict(row, pose, inp.stamp)
        mem.absent = row.status in ABSENT or verdict == "absent"
        mem.row_ok = row.has_lanes and mem.heading_ok(pose) and verdict == "drive"
        mem.drive_decided = False
        if pose is not None and mem.row_ok:
            self._follow_row(row, pose, inp.stamp)
            self._note_reach(row, pose)
        mem.frame_goal = self._frame_goal(row, pose) if mem.row_ok else None
        mem.last_stamp = inp.stamp
        self._count_absent(row, pose, inp.stamp)
        if mem.absent:
            mem.unusable_since = None
        elif not mem.row_ok and mem.unusable_since is None:
            mem.unusable_since = inp.stamp
        return Status.SUCCESS

    def _confidence_verdict(self, row: RowResult, pose: Pose2D | None, stamp: float) -> str:
        """What the mission makes of lines below rows.min_confidence: "drive" them (mode "slow":
        at most low_confidence_v, for at most ``low_confidence_max_s`` of driving since the last
        confident lines; then the mission fails, see ``lost_reason``), take them as "absent" (no
        row: coast along the row frame, end-of-row counters run) when they point more than
        ``goal_max_heading_error_deg`` off the row frame, or "unusable" (mode "fallback"). Junk
        fits from a few trunks must not steer the rover for long or across the row."""
        mem, cfg = self.mem, self.mem.cfg
        if not row.has_lanes:
            return "drive"  # nothing to judge (row_ok is False anyway)
        if not row.low_confidence:
            mem.low_s = 0.0
            return "drive"
        if cfg.low_confidence != "slow" or not mem.started:
            return "unusable" if cfg.low_confidence == "fallback" else "drive"
        frame = mem.row_frame
        if frame is not None and pose is not None:
            err = math.remainder(row_heading(pose, row.lane_left, row.lane_right) - frame.heading, 2.0 * math.pi)
            if abs(err) > math.radians(cfg.goal_max_heading_error_deg):
                return "absent"
        if mem.last_stamp is not None:
            mem.low_s += max(stamp - mem.last_stamp, 0.0)
        if cfg.low_confidence_max_s >= 0 and mem.low_s > cfg.low_confidence_max_s + 1e-9:
            if not mem.lost_reason:
                mem.lost_reason = f"row lines below rows.min_confidence for {cfg.low_confidence_max_s:g} s of driving"
            return "unusable"
        return "drive"

    def _follow_row(self, row: RowResult, pose: Pose2D, stamp: float) -> None:
        """Fix the row frame at the first trusted frame after the start, then let its heading
        follow lines from two seen borders that agree (one_side lines share one slope, so they
        always "agree"), at most ``row_heading_max_rate`` fast."""
        mem, cfg = self.mem, self.mem.cfg
        if mem.row_frame is None:
            if mem.started and mem.trusted(row):
                mem.row_frame = RowFrame.at_row_start(pose, row.lane_left, row.lane_right)
            return
        if row.status != RowStatus.OK or not lanes_agree(row.lane_left, row.lane_right, cfg.row_heading_max_spread_deg):
            return
        dt = max(stamp - mem.last_stamp, 0.0) if mem.last_stamp is not None else 0.0
        heading = row_heading(pose, row.lane_left, row.lane_right)
        mem.row_frame = mem.row_frame.follow(heading, heading_gain(dt, cfg.row_heading_tau), cfg.row_heading_max_rate * dt)

    def _frame_goal(self, row: RowResult, pose: Pose2D | None) -> Pose2D | None:
        """This frame's fallback goal candidate: the lane centre, with the row frame's heading;
        None when the lines point more than ``goal_max_heading_error_deg`` off the row frame
        (e.g. one border taken from the row end while the rover turns)."""
        if pose is None:
            return None
        goal = lane_centre_pose(row.lane_left, row.lane_right, pose)
        frame = self.mem.row_frame
        if frame is None:
            return goal
        if abs(math.remainder(goal.yaw - frame.heading, 2.0 * math.pi)) > math.radians(self.mem.cfg.goal_max_heading_error_deg):
            return None
        return Pose2D(goal.x, goal.y, math.remainder(frame.heading, 2.0 * math.pi))

    def _note_reach(self, row: RowResult, pose: Pose2D) -> None:
        """Keep the along-row position of the farthest row point measured so far: how far the
        row is known to go on (a camera loses the last trees metres before it reaches them)."""
        mem = self.mem
        if mem.row_frame is None or row.status not in (RowStatus.OK, RowStatus.ONE_SIDE) or not math.isfinite(row.reach):
            return
        along = mem.row_frame.to_row(pose.x + row.reach * math.cos(pose.yaw), pose.y + row.reach * math.sin(pose.yaw))[0]
        mem.row_reach = along if mem.row_reach is None else max(mem.row_reach, along)

    def _count_absent(self, row: RowResult, pose: Pose2D | None, stamp: float) -> None:
        """Time and path length since the rows went out of view (end-of-row test)."""
        mem, cfg = self.mem, self.mem.cfg
        if not mem.absent:
            mem.absent_since, mem.absent_distance, mem.absent_last_pose = None, 0.0, None
            return
        if mem.absent_since is None:
            mem.absent_since, mem.absent_distance = stamp, 0.0
            mem.absent_needed = cfg.end_of_row_distance
            if cfg.end_of_row_past_reach >= 0 and mem.row_reach is not None and mem.row_frame is not None and pose is not None:
                ahead = mem.row_reach + cfg.end_of_row_past_reach - mem.row_frame.to_row(pose.x, pose.y)[0]
                mem.absent_needed = max(mem.absent_needed, ahead)
        elif pose is not None and mem.absent_last_pose is not None:
            mem.absent_distance += math.hypot(pose.x - mem.absent_last_pose.x, pose.y - mem.absent_last_pose.y)
        mem.absent_last_pose = pose


class WaitForStart(_Leaf):
    def update(self) -> Status:
        row: RowResult = self.bb.row
        trusted = row.status.usable and self.mem.trusted(row)
        if self.bb.start or (not self.mem.wait_for_start and trusted):
            mem = self.mem
            mem.started = True
            pose = self.bb.pose
            if pose is not None and row.has_lanes and trusted:
                mem.row_frame = RowFrame.at_row_start(pose, row.lane_left, row.lane_right)
            mem.events.emit(self.bb.stamp, "start", trigger="topic" if self.bb.start else "first_usable_frame")
            return Status.SUCCESS
        self.mem.set_output(command(0.0, 0.0, "idle"), "waiting")
        return Status.RUNNING


class CancelRequested(_Leaf):
    """SUCCESS once the cancel variable is set: the selector then invalidates Navigate?."""

    def update(self) -> Status:
        if not self.bb.cancel:
            return Status.FAILURE
        self.mem.outcome = "cancelled"
        self.mem.events.emit(self.bb.stamp, "cancel")
        return Status.SUCCESS


class EndOfRow(_Leaf):
    def update(self) -> Status:
        mem, cfg = self.mem, self.mem.cfg
        if mem.absent_since is None:
            return Status.FAILURE
        elapsed = self.bb.stamp - mem.absent_since
        # both limits stretch alike when the row was seen to go on (MissionConfig.end_of_row_past_reach)
        stretch = mem.absent_needed / cfg.end_of_row_distance  # > 0 (config_ranges)
        if elapsed < cfg.end_of_row_time * stretch and mem.absent_distance < mem.absent_needed:
            return Status.FAILURE
        mem.outcome = "end_of_row"
        mem.events.emit(self.bb.stamp, "end_of_row", absent_s=round(elapsed, 6), absent_m=round(mem.absent_distance, 6))
        return Status.SUCCESS


class SelectTarget(_Leaf):
    """SUCCESS with the nearest-ahead target not yet approached, within the lateral limit of the
    rover. A target within ``same_stop_distance`` along the row of an approached one is marked
    done without a stop (``target_skipped``): the rover already stood beside it."""

    def update(self) -> Status:
        mem, pose = self.mem, self.bb.pose
        if mem.row_frame is None or pose is None:
            return Status.FAILURE
        frame = mem.row_frame
        done = [(t.id, frame.offset_from(pose, t.position_odom[:2])[0]) for t in mem.tracker.targets if t.approached]
        best, best_x = None, math.inf
        for t in mem.tracker.targets:
            if t.approached:
                continue
            along, across = frame.offset_from(pose, t.position_odom[:2])
            if abs(across) > mem.cfg.target_max_lateral:
                continue
            twin = next((i for i, x in done if abs(along - x) <= mem.cfg.same_stop_distance), None)
            if twin is not None:
                t.approached = True
                mem.events.emit(self.bb.stamp, "target_skipped", id=t.id, same_stop_as=twin)
                continue
            if along < best_x:
                best, best_x = t, along
        if best is None:
            return Status.FAILURE
        mem.target_id = best.id
        return Status.SUCCESS


class Approach(_Leaf):
    """Drives the row until x_rover >= x_target (+ offset) in the row frame (thesis 5.3)."""

    def update(self) -> Status:
        mem, pose = self.mem, self.bb.pose
        target = mem.target(mem.target_id)
        if target is None or pose is None or mem.row_frame is None:
            return Status.FAILURE
        xy = (target.position_odom[0], target.position_odom[1])
        if mem.row_frame.reached(pose, xy, mem.cfg.reach_offset):
            x_rover = mem.row_frame.to_row(pose.x, pose.y)[0]
            x_target = mem.row_frame.to_row(*xy)[0]
            mem.events.emit(self.bb.stamp, "target_reached", id=target.id, x_rover=round(x_rover, 6), x_target=round(x_target, 6))
            return Status.SUCCESS
        result = self.drive_row()
        if result is None:
            return Status.FAILURE  # rows unusable: the fallback branch takes over this frame
        mem.set_output(result, "approaching")
        return Status.RUNNING


class Pause(_Leaf):
    """v = w = 0 for ``mission.pause_s`` seconds of frame time."""

    def __init__(self, name: str, mem: _Memory, namespace: str) -> None:
        super().__init__(name, mem, namespace)
        self.t0: float | None = None

    def initialise(self) -> None:
        self.t0 = self.bb.stamp
        self.mem.unusable_since = None  # a deliberate stop: a blocked run restarts after it
        self.mem.events.emit(self.t0, "pause_start", id=self.mem.target_id)

    def update(self) -> Status:
        if self.t0 is not None and self.bb.stamp - self.t0 >= self.mem.cfg.pause_s:
            self.mem.events.emit(self.bb.stamp, "pause_end", id=self.mem.target_id)
            self.t0 = None
            return Status.SUCCESS
        self.mem.set_output(command(0.0, 0.0, "pause"), "paused")
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self.t0 is not None:  # interrupted (cancel)
            self.mem.events.emit(self.bb.stamp, "pause_end", id=self.mem.target_id, interrupted=True)
            self.t0 = None


class MarkDone(_Leaf):
    def update(self) -> Status:
        target = self.mem.target(self.mem.target_id)
        if target is None:
            return Status.FAILURE
        target.approached = True
        self.mem.target_id = None
        return Status.SUCCESS


class RowNavigation(_Leaf):
    def update(self) -> Status:
        result = self.drive_row()
        if result is None:
            return Status.FAILURE
        self.mem.set_output(result, "navigating")
        return Status.RUNNING


class Fallback(_Leaf):
    """Back to the last good lane centre and re-align (thesis 5.1), then hold still until rows are
    usable. FAILURE (mission failure) without a goal or pose, on the controller's timeout, or
    when rows stay unusable for ``mission.recovery_wait_s`` after the manoeuvre."""

    def __init__(self, name: str, mem: _Memory, namespace: str) -> None:
        super().__init__(name, mem, namespace)
        self.t0: float | None = None  # stamp the manoeuvre started (None when not manoeuvring)
        self.for_block = False  # the manoeuvre is the recovery from a standstill ("blocked")
        self.finished = False  # manoeuvre done, waiting for usable rows
        self.t_done = 0.0

    def initialise(self) -> None:
        self.t0, self.finished, self.for_block = None, False, False

    def _fail(self, reason: str) -> Status:
        mem = self.mem
        if self.t0 is not None:
            mem.events.emit(self.bb.stamp, "fallback_end", reason=reason)
            self.t0 = None
        mem.outcome = "failed"
        mem.events.emit(self.bb.stamp, "failure", reason=reason)
        return Status.FAILURE

    def update(self) -> Status:
        mem, pose = self.mem, self.bb.pose
        if mem.lost_reason:  # no recovery: a manoeuvre would steer on the same doubtful lines
            return self._fail(mem.lost_reason)
        if pose is None:
            return self._fail("no odometry for the fallback")
        if self.finished:
            if self.bb.stamp - self.t_done > mem.cfg.recovery_wait_s:
                return self._fail("rows still unusable after the fallback manoeuvre")
            mem.set_output(command(0.0, 0.0, "fallback"), "fallback")
            return Status.RUNNING
        if mem.blocked and self.t0 is not None and not self.for_block:
            # a standstill declared during another manoeuvre (its time excludes the fallback's
            # frames) replaces it: its goal, or the mission's failure
            mem.fallback.cancel()
            mem.events.emit(self.bb.stamp, "fallback_end", reason="blocked")
            self.t0 = None
        if self.t0 is None:
            self.for_block = mem.blocked
            if mem.blocked and mem.blocked_goal is None:
                return self._fail(f"blocked: {mem.blocked_reason}")
            goal = mem.blocked_goal if mem.blocked else mem.last_good_goal
            if goal is None:
                return self._fail("no lane centre seen yet to fall back to")
            mem.fallback.start(goal, pose, self.bb.stamp)
            self.t0 = self.bb.stamp
            trigger = "blocked" if mem.blocked else "nmpc_bad_input" if mem.row_ok else ("heading" if self.bb.row.has_lanes else "rows_unusable")
            mem.events.emit(self.t0, "fallback_start", trigger=trigger, status=self.bb.row.status.value, heading_ok=mem.heading_ok(pose), goal=[round(goal.x, 6), round(goal.y, 6), round(goal.yaw, 6)])
        t0 = time.perf_counter()
        v, w, done = mem.fallback.step(pose, self.bb.stamp)
        if v > 0.0 and mem.nmpc.free_distance(pose, self.bb.row.path_obstacles) < mem.cfg.coast_stop_distance:
            v = 0.0  # the manoeuvre ignores the lane lines: it stops for what stands on its path
        mem.control_ms += (time.perf_counter() - t0) * 1e3
        if mem.fallback.failed:
            return self._fail("fallback timeout")
        if done:
            mem.events.emit(self.bb.stamp, "fallback_end", reason="done")
            self.t0, self.finished, self.t_done = None, True, self.bb.stamp
            mem.blocked = False  # the row navigation may take over again
        mem.set_output(command(v, w, "fallback"), "fallback")
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self.t0 is not None:  # pre-empted
            reason = "cancelled" if self.mem.outcome == "cancelled" else "rows_seen"
            self.mem.fallback.cancel()
            self.mem.events.emit(self.bb.stamp, "fallback_end", reason=reason)
            self.t0 = None
        if new_status == Status.INVALID:
            self.finished = False


class Idle(_Leaf):
    STATES = {"end_of_row": "idle", "cancelled": "cancelled", "failed": "failed"}

    def update(self) -> Status:
        self.mem.set_output(command(0.0, 0.0, "idle"), self.STATES.get(self.mem.outcome, "idle"))
        return Status.RUNNING


_namespaces = itertools.count(1)


def _unregister(clients: list[py_trees.blackboard.Client]) -> None:
    for client in clients:
        client.unregister(clear=True)


class Mission:
    """The behaviour tree plus its memory; one ``tick`` per frame."""

    def __init__(
        self,
        cfg: MissionConfig,
        nmpc: RowController,
        fallback: RecoveryController,
        tracker: TargetTracker,
        events: EventLog | None = None,
        wait_for_start: bool | None = None,
    ) -> None:
        check_config(cfg)
        self.mem = _Memory(
            cfg=cfg,
            nmpc=nmpc,
            fallback=fallback,
            tracker=tracker,
            events=events if events is not None else EventLog(),
            wait_for_start=cfg.start_on_topic if wait_for_start is None else wait_for_start,
        )
        ns = f"/rowbag_mission_{next(_namespaces)}"  # one blackboard namespace per mission
        self.namespace = ns
        m = self.mem
        self._topics = Topics2BB("Topics2BB", m, ns)
        target = py_trees.composites.Sequence(
            "Target",
            memory=True,
            children=[SelectTarget("Target not approached?", m, ns), Approach("Approach", m, ns), Pause("Pause", m, ns), MarkDone("Mark done", m, ns)],
        )
        navigate = py_trees.composites.Selector(
            "Navigate?",
            memory=False,
            children=[
                EndOfRow("End of row?", m, ns),
                py_trees.decorators.SuccessIsFailure("Resume row", target),
                RowNavigation("Row navigation", m, ns),
                Fallback("Fallback", m, ns),
            ],
        )
        move = py_trees.composites.Selector("Move or be cancelled", memory=False, children=[CancelRequested("Cancel?", m, ns), navigate])
        tasks = py_trees.composites.Sequence(
            "Tasks",
            memory=True,
            children=[WaitForStart("Start?", m, ns), py_trees.decorators.FailureIsSuccess("Mission over", move), Idle("Idle", m, ns)],
        )
        self.root = py_trees.composites.Parallel(
            "Root", policy=ParallelPolicy.SuccessOnAll(synchronise=False), children=[self._topics, tasks]
        )
        self.root.setup_with_descendants()
        self._bb = self._topics.bb
        # py_trees' blackboard is process-global: drop this mission's keys when it is collected
        clients = [b.bb for b in self.root.iterate() if isinstance(b, _Leaf)]
        self._finalizer = weakref.finalize(self, _unregister, clients)

    def close(self) -> None:
        """Remove this mission's variables from the (process-global) blackboard now."""
        self._finalizer()

    @property
    def events(self) -> EventLog:
        return self.mem.events

    @property
    def state(self) -> str:
        return self.mem.output.state if self.mem.output is not None else "waiting"

    @property
    def finished(self) -> bool:
        """The mission is over (end of row, cancelled or failed): the tree idles from now on."""
        return self.mem.outcome != ""

    def request_start(self) -> None:
        """The start topic fired (latched until the mission starts)."""
        self._bb.start = True

    def request_cancel(self) -> None:
        """The cancel topic fired (latched)."""
        self._bb.cancel = True

    def tick(self, inp: MissionInput) -> MissionOutput:
        self._topics.pending = inp
        self.mem.control_ms = 0.0
        self.mem.output = None
        self.root.tick_once()
        self.mem.track_standstill(inp.stamp, inp.pose)
        out = self.mem.output
        if out is None:  # every path through the tree sets an output; guard against a silent stop
            out = MissionOutput(command(0.0, 0.0, "safe"), "failed")
        out.control_ms = self.mem.control_ms
        return out

    def ascii(self) -> str:
        """The tree as text (py_trees.display)."""
        return py_trees.display.ascii_tree(self.root)

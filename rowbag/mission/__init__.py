"""Targets and mission (thesis 5.3, 5.4): fruit-box detection, tracking, approach, behaviour tree."""

from rowbag.mission.approach import RowFrame
from rowbag.mission.events import EventLog
from rowbag.mission.odom_buffer import OdomBuffer
from rowbag.mission.targets import TargetDetector
from rowbag.mission.tracker import TargetTracker
from rowbag.mission.tree import Mission, MissionInput, MissionOutput

__all__ = [
    "EventLog",
    "Mission",
    "MissionInput",
    "MissionOutput",
    "OdomBuffer",
    "RowFrame",
    "TargetDetector",
    "TargetTracker",
]

"""Which topic plays which role in the pipeline, from message types (and a few name rules).

Rules (predictable, reported in ``Roles.notes`` when a choice was made):

- cloud: ``sensor_msgs/PointCloud2``;  gps: ``sensor_msgs/NavSatFix``;  odom: ``nav_msgs/Odometry``;
  camera_info: ``sensor_msgs/CameraInfo``;  cmd_vel: ``geometry_msgs/Twist`` or ``TwistStamped``.
- rgb / depth: ``sensor_msgs/Image`` or ``CompressedImage``; a topic whose name contains "depth"
  is a depth candidate, every other one an rgb candidate (the encoding is only known per message,
  so the name decides; override with ``--rgb-topic`` / ``--depth-topic``).
- tf / tf_static: ``tf2_msgs/TFMessage`` on a topic named ``tf_static`` (last name component)
  is tf_static, other TFMessage topics are tf.
- start / cancel: ``std_msgs/Empty`` or ``Bool`` topics whose name contains "start" / "cancel".
- Several candidates: prefer a name containing the role's hint (``cmd_vel``, ``odom``, ``points``,
  ``color``, ``aligned``), then the most messages, then the alphabetically first name. camera_info
  prefers the topic sharing the longest prefix with the chosen depth (else rgb) topic.
- Topics of unknown type (no definition in the bag or the standard messages) never get a role.
- Overrides (``TopicsConfig``) win; an override naming a topic the bag lacks, or a topic of an
  incompatible type, is an InputError listing the bag's topics.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from rowbag.config import TopicsConfig
from rowbag.errors import InputError
from rowbag.io.reader import TopicInfo, topic_list

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "cloud": ("sensor_msgs/msg/PointCloud2",),
    "rgb": IMAGE_TYPES,
    "depth": IMAGE_TYPES,
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "gps": ("sensor_msgs/msg/NavSatFix",),
    "odom": ("nav_msgs/msg/Odometry",),
    "cmd_vel": ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"),
    "tf": ("tf2_msgs/msg/TFMessage",),
    "tf_static": ("tf2_msgs/msg/TFMessage",),
    "start": ("std_msgs/msg/Empty", "std_msgs/msg/Bool"),
    "cancel": ("std_msgs/msg/Empty", "std_msgs/msg/Bool"),
}
ROLE_NAMES = tuple(ROLE_TYPES)
_HINTS = {"cloud": "points", "rgb": "color", "depth": "aligned", "odom": "odom", "cmd_vel": "cmd_vel", "gps": "fix"}


@dataclass
class Roles:
    cloud: str | None = None
    rgb: str | None = None
    depth: str | None = None
    camera_info: str | None = None
    gps: str | None = None
    odom: str | None = None
    cmd_vel: str | None = None
    tf: str | None = None
    tf_static: str | None = None
    start: str | None = None
    cancel: str | None = None
    notes: list[str] = field(default_factory=list)

    def role_of(self, topic: str) -> str | None:
        """The role ``topic`` was given, if any."""
        return next((r for r in ROLE_NAMES if getattr(self, r) == topic), None)

    def as_dict(self) -> dict[str, str | None]:
        return {r: getattr(self, r) for r in ROLE_NAMES}


def _is_candidate(role: str, info: TopicInfo) -> bool:
    if not info.known or info.msgtype not in ROLE_TYPES[role]:
        return False
    name = info.name.lower()
    if role in ("rgb", "depth"):
        return ("depth" in name) == (role == "depth")
    if role in ("tf", "tf_static"):
        return (name.rstrip("/").rsplit("/", 1)[-1] == "tf_static") == (role == "tf_static")
    if role in ("start", "cancel"):
        return role in name
    return True


def _rank(role: str, infos: list[TopicInfo]) -> list[TopicInfo]:
    hint = _HINTS.get(role, "\0")
    return sorted(infos, key=lambda t: (hint not in t.name.lower(), -t.count, t.name))


def _why(role: str, ranked: list[TopicInfo]) -> str:
    """Which rule separated the chosen topic from the runner-up."""
    first, second = ranked[0], ranked[1]
    hint = _HINTS.get(role)
    if hint and (hint in first.name.lower()) != (hint in second.name.lower()):
        return f"name contains '{hint}'"
    if first.count != second.count:
        return "most messages"
    return "alphabetically first"


def _choose(role: str, infos: list[TopicInfo], notes: list[str], near: str | None = None) -> str | None:
    if not infos:
        return None
    if near is not None:
        ranked = sorted(infos, key=lambda t: (-len(os.path.commonprefix([t.name, near])), -t.count, t.name))
    else:
        ranked = _rank(role, infos)
    if len(ranked) > 1:
        why = f"longest common prefix with {near}" if near is not None else _why(role, ranked)
        notes.append(f"{role}: {len(ranked)} candidates ({', '.join(t.name for t in ranked)}); chose {ranked[0].name} ({why})")
    return ranked[0].name


def _check_override(role: str, topic: str, topics: Mapping[str, TopicInfo]) -> None:
    if topic not in topics:
        raise InputError(f"--{role.replace('_', '-')}-topic {topic}: bag has no such topic; it has: {topic_list(dict(topics))}")
    info = topics[topic]
    if info.msgtype not in ROLE_TYPES[role]:
        raise InputError(f"--{role.replace('_', '-')}-topic {topic} is {info.msgtype}; the {role} role needs "
                         f"{' or '.join(ROLE_TYPES[role])}")


def detect_roles(topics: Mapping[str, TopicInfo], overrides: TopicsConfig | None = None) -> Roles:
    """Assign roles to ``topics`` (``Bag.topics``); ``overrides`` fields that are set win."""
    overrides = overrides or TopicsConfig()
    roles = Roles()
    forced = {f.name: getattr(overrides, f.name) for f in dataclasses.fields(overrides) if getattr(overrides, f.name)}
    for role, topic in forced.items():
        _check_override(role, topic, topics)
        setattr(roles, role, topic)
    taken = set(forced.values())
    for role in ROLE_NAMES:
        if role in forced or role == "camera_info":
            continue
        cands = [t for t in topics.values() if t.name not in taken and _is_candidate(role, t)]
        setattr(roles, role, _choose(role, cands, roles.notes))
    if "camera_info" not in forced:
        cands = [t for t in topics.values() if _is_candidate("camera_info", t)]
        roles.camera_info = _choose("camera_info", cands, roles.notes, near=roles.depth or roles.rgb)
    return roles


def require(roles: Roles, role: str, bag: Any) -> str:
    """The topic of ``role``, or InputError 'bag has no <role> topic; it has: /a (type), ...'.

    ``bag`` is a Bag or its ``topics`` mapping.
    """
    topic = getattr(roles, role)
    if topic is None:
        topics = bag.topics if hasattr(bag, "topics") else bag
        raise InputError(f"bag has no {role} topic; it has: {topic_list(dict(topics))}")
    return topic

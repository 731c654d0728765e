"""Message type stores: the standard ROS ones and per-bag stores built from embedded schemas.

Every decoded message is a rosbags message object, so fields have their ROS names as attributes
whatever the bag format (``msg.header.stamp.sec``, ``msg.data`` as a numpy uint8 array).
"""

from __future__ import annotations

from functools import lru_cache

from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

MSG_SEPARATOR = "=" * 80 + "\n"


@lru_cache(maxsize=None)
def ros2_store() -> Typestore:
    """The ROS 2 Humble standard message store (used to write and as a decoding fallback)."""
    return get_typestore(Stores.ROS2_HUMBLE)


@lru_cache(maxsize=None)
def ros1_store() -> Typestore:
    """The ROS 1 Noetic standard message store (ROS 1 headers carry ``seq``), completed with the
    ROS 2 types Noetic's store lacks (e.g. ``tf2_msgs/msg/TFMessage``), which then use ROS 1 headers."""
    store = get_typestore(Stores.ROS1_NOETIC)
    missing = {k: v for k, v in ros2_store().fielddefs.items() if k not in store.fielddefs}
    store.register(missing)
    return store


def types_from_schema(msgtype: str, encoding: str, text: str) -> dict:
    """Parse an embedded schema (``ros2msg``/``ros1msg`` or ``ros2idl``) into a rosbags typesdict."""
    if encoding in ("ros2idl", "idl"):
        if text.startswith(MSG_SEPARATOR + "IDL: "):
            typs: dict = {}
            for part in text.split(MSG_SEPARATOR)[1:]:
                typs.update(get_types_from_idl(part.split("\n", 1)[1]))
            return typs
        return get_types_from_idl(text)
    return get_types_from_msg(text, msgtype)


class BagTypes:
    """A typestore for one bag: the bag's embedded schemas, else the standard store's definition.

    ``add`` returns whether the type can be decoded; a type with neither an embedded schema nor a
    standard definition (or an unparsable schema) is *unknown* and is not decoded.
    """

    def __init__(self, fallback: Typestore) -> None:
        self.fallback = fallback
        self.store = get_typestore(Stores.EMPTY)
        self.known: set[str] = set()
        self.errors: dict[str, str] = {}

    def add(self, msgtype: str, encoding: str = "", text: str = "") -> bool:
        if msgtype in self.known:
            return True
        typs: dict = {}
        if text.strip():
            try:
                typs = types_from_schema(msgtype, encoding, text)
            except Exception as exc:  # noqa: BLE001 - any parse failure makes the type unknown
                self.errors[msgtype] = f"unparsable schema: {exc}".splitlines()[0]
                typs = {}
        if not typs and msgtype in self.fallback.fielddefs:
            typs = _closure(self.fallback, msgtype)
        if not typs:
            self.errors.setdefault(msgtype, "no definition in the bag or the standard message set")
            return False
        # Keep definitions already registered (first wins); register only the new names.
        fresh = {k: v for k, v in typs.items() if k not in self.store.fielddefs}
        try:
            self.store.register(fresh)
            self.store.get_msgdef(msgtype)
        except Exception as exc:  # noqa: BLE001
            self.errors[msgtype] = f"cannot register type: {exc}".splitlines()[0]
            return False
        self.known.add(msgtype)
        return True


def _closure(store: Typestore, msgtype: str) -> dict:
    """``msgtype`` and every type it references, from ``store``."""
    out: dict = {}
    todo = [msgtype]
    while todo:
        name = todo.pop()
        if name in out or name not in store.fielddefs:
            continue
        out[name] = store.fielddefs[name]
        for _fname, desc in store.fielddefs[name][1]:
            kind, arg = desc
            if kind == 2:  # Nodetype.NAME
                todo.append(arg)
            elif kind in (3, 4):  # ARRAY / SEQUENCE
                sub_kind, sub = arg[0]
                if sub_kind == 2:
                    todo.append(sub)
    return out


def convert(msg: object, store: Typestore) -> object:
    """Rebuild a message object with ``store``'s class of the same type (e.g. ROS 2 → ROS 1).

    Fields are matched by name, then case-insensitively (ROS 1 ``K`` ↔ ROS 2 ``k``); fields the
    source lacks (ROS 1 ``header.seq``) are 0; fields the target lacks are dropped.
    """
    typename = msg.__msgtype__  # type: ignore[attr-defined]
    lower = {name.lower(): name for name in vars(msg)}
    kwargs = {}
    for name, _desc in store.fielddefs[typename][1]:
        src = name if hasattr(msg, name) else lower.get(name.lower())
        value = getattr(msg, src) if src is not None else 0
        if hasattr(value, "__msgtype__"):
            value = convert(value, store)
        elif isinstance(value, list):
            value = [convert(v, store) if hasattr(v, "__msgtype__") else v for v in value]
        kwargs[name] = value
    return store.types[typename](**kwargs)

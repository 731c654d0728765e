"""Write MCAP files of ROS messages that Foxglove, rosbags and mcap-ros2-support can decode.

Schemas are the standard message definitions (``ros2msg`` text generated from the rosbags
typestore, dependencies appended as ``MSG:`` sections). Output bytes depend only on the input:
no wall-clock time is written anywhere. ``encoding="ros1"`` writes a ROS 1 MCAP (``ros1msg``
schemas, ``ros1`` message encoding) — the layout ``mcap-ros1-support`` and ``rosbag2mcap`` use.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.writer import CompressionType, Writer
from rosbags.typesys.store import Typestore

from rowbag.io.messages import to_nanoseconds
from rowbag.io.typestore import convert, ros1_store, ros2_store

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
LIBRARY = "rowbag"  # fixed library string: the mcap default embeds the package version


class McapWriter:
    """``with McapWriter(path) as w: w.write("/points", "sensor_msgs/msg/PointCloud2", msg, t)``."""

    def __init__(
        self,
        path: str | Path,
        compression: str = "zstd",
        encoding: str = "ros2",
        chunk_size: int = 1024 * 1024,
        typestore: Typestore | None = None,
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, not {compression!r}")
        if encoding not in ("ros2", "ros1"):
            raise ValueError(f"encoding must be 'ros2' or 'ros1', not {encoding!r}")
        self.path = Path(path)
        self.encoding = encoding
        self.store = typestore or (ros2_store() if encoding == "ros2" else ros1_store())
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._writer.start(profile=encoding, library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._sequence: dict[int, int] = {}
        self._closed = False

    def _channel(self, topic: str, msgtype: str) -> int:
        key = (topic, msgtype)
        if key not in self._channels:
            if msgtype not in self._schemas:
                text, _md5 = self.store.generate_msgdef(msgtype, ros_version=2 if self.encoding == "ros2" else 1)
                name = msgtype.replace("/msg/", "/") if self.encoding == "ros1" else msgtype
                self._schemas[msgtype] = self._writer.register_schema(
                    name=name, encoding=f"{self.encoding}msg", data=text.encode()
                )
            self._channels[key] = self._writer.register_channel(
                topic=topic, message_encoding="cdr" if self.encoding == "ros2" else "ros1",
                schema_id=self._schemas[msgtype], metadata={},
            )
        return self._channels[key]

    def declare(self, topic: str, msgtype: str) -> None:
        """Register ``topic`` now (its schema and channel), before or without any message."""
        self._channel(topic, msgtype)

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        if self.encoding == "ros2":
            return bytes(self.store.serialize_cdr(msg, msgtype))
        if msgtype in self.store.types and not isinstance(msg, self.store.types[msgtype]):
            msg = convert(msg, self.store)
        return bytes(self.store.serialize_ros1(msg, msgtype))

    def write(self, topic: str, msgtype: str, msg: Any, log_time: float, publish_time: float | None = None) -> None:
        """Append ``msg`` (a rosbags message object of ``msgtype``) on ``topic`` at ``log_time`` s."""
        self.write_raw(topic, msgtype, self.serialize(msg, msgtype), log_time, publish_time)

    def write_raw(self, topic: str, msgtype: str, data: bytes, log_time: float, publish_time: float | None = None) -> None:
        """Append already-serialised bytes (used to write deliberately broken messages in tests)."""
        cid = self._channel(topic, msgtype)
        seq = self._sequence.get(cid, 0)
        self._sequence[cid] = seq + 1
        t = to_nanoseconds(log_time)
        p = t if publish_time is None else to_nanoseconds(publish_time)
        self._writer.add_message(channel_id=cid, log_time=t, data=data, publish_time=p, sequence=seq)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._file.close()

    def __enter__(self) -> McapWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

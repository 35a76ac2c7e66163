"""ROS bags on the robot side: read a recording's messages and write a copy with one more topic (no ROS install).

Reads a ROS 1 ``.bag``, a ROS 2 bag folder (``metadata.yaml`` with ``.db3`` or ``.mcap`` storage) and a
single ``.db3`` / ``.mcap`` file: the bag of its folder when that folder's ``metadata.yaml`` lists it,
else the file alone (its own topic table; so a bare MCAP from any recorder reads too). The copy is in
the input's format: a ``.bag`` for a ``.bag``, a ROS 2 folder with the same storage for the rest.

The messages the filter needs become plain values here: ``image_rgb`` (sensor_msgs/Image in any
encoding rosbags-image converts, or CompressedImage) -> uint8 RGB (rows, columns, 3); ``odom_speed``
(nav_msgs/Odometry) -> twist.twist.linear.x, m/s; ``cmd_velocity`` (geometry_msgs/Twist or
TwistStamped) -> (linear.x m/s, angular.z rad/s); ``header_stamp_s`` -> the header stamp, s.

rosbags and rosbags-image (pure Python) are the ``ros`` extra (``pip install "dcbf[ros]"``), imported
only inside these functions, so the base robot install (numpy, onnxruntime, OpenCV) runs without them.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
ODOM_TYPES = ("nav_msgs/msg/Odometry",)
CMD_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
ROS2_SUFFIXES = {".db3": "sqlite3", ".mcap": "mcap"}
INSTALL_HINT = 'reading ROS bags needs the ros extra: pip install "dcbf[ros]" (rosbags, rosbags-image)'


def _rosbags():
    """The rosbags modules this file uses; ValueError with the install line when the extra is missing."""
    try:
        import rosbags.image  # noqa: F401  (rosbags-image)
        from rosbags import highlevel, rosbag1, rosbag2, typesys
    except ImportError as err:
        raise ValueError(f"{INSTALL_HINT} ({err})") from None
    return highlevel, rosbag1, rosbag2, typesys


@dataclass(frozen=True)
class BagFormat:
    """What a bag path is: 'ros1' (a .bag file) or 'ros2' with its storage ('sqlite3' or 'mcap')."""

    ros: str
    storage: str | None
    folder: Path
    """What rosbags opens: the .bag file, or the ROS 2 bag folder (a temporary one for a bare file)."""

    def output_path(self, out_dir: Path, name: str) -> Path:
        """Where the copy named ``name`` goes in ``out_dir``: ``name.bag`` (ROS 1) or the folder ``name`` (ROS 2)."""
        return out_dir / (f"{name}.bag" if self.ros == "ros1" else name)


def _listed(folder: Path, file: Path) -> bool:
    meta = folder / "metadata.yaml"
    return meta.is_file() and file.name in meta.read_text()


def _bare_folder(file: Path, tmp: Path) -> Path:
    """A ROS 2 bag folder in ``tmp`` around a bare .db3 / .mcap ``file``: a link to it and a metadata.yaml from its own tables."""
    from rosbags.rosbag2.storage_mcap import McapReader
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

    storage = ROS2_SUFFIXES[file.suffix]
    reader = McapReader(file) if storage == "mcap" else Sqlite3Reader(file)
    reader.open()
    try:
        connections, meta = list(reader.connections), reader.metadata
    finally:
        reader.close()
    folder = tmp / file.stem
    folder.mkdir()
    (folder / file.name).symlink_to(file.resolve())
    count = meta.message_count
    start = meta.start_time if count else 0
    duration = max(0, meta.end_time - meta.start_time - 1) if count else 0
    topics = [
        {
            "topic_metadata": {"name": c.topic, "type": c.msgtype, "serialization_format": c.ext.serialization_format,
                               "offered_qos_profiles": [], "type_description_hash": c.digest or ""},
            "message_count": c.msgcount,
        }
        for c in connections
    ]
    from ruamel.yaml import YAML  # a rosbags dependency

    info = {"rosbag2_bagfile_information": {
        "version": 9, "storage_identifier": storage, "relative_file_paths": [file.name], "message_count": count,
        "duration": {"nanoseconds": duration}, "starting_time": {"nanoseconds_since_epoch": start},
        "topics_with_message_count": topics, "compression_format": "", "compression_mode": "", "custom_data": None,
        "ros_distro": "", "files": [{"path": file.name, "starting_time": {"nanoseconds_since_epoch": start},
                                      "duration": {"nanoseconds": duration}, "message_count": count}],
    }}
    with (folder / "metadata.yaml").open("w") as f:
        YAML(typ="safe").dump(info, f)
    return folder


@contextmanager
def bag_format(path: str | Path) -> Iterator[BagFormat]:
    """The ``BagFormat`` of ``path`` (a temporary folder for a bare ROS 2 file lives while the context does); ValueError otherwise."""
    _rosbags()
    path = Path(path)
    if not path.exists():
        raise ValueError(f"no bag at {path}")
    if path.is_dir():
        meta = path / "metadata.yaml"
        if not meta.is_file():
            raise ValueError(f"{path} is a folder without metadata.yaml, not a ROS 2 bag")
        text = meta.read_text()
        storage = "mcap" if "storage_identifier: mcap" in text else "sqlite3"
        yield BagFormat("ros2", storage, path)
    elif path.suffix == ".bag":
        yield BagFormat("ros1", None, path)
    elif path.suffix in ROS2_SUFFIXES:
        if _listed(path.parent, path):
            yield BagFormat("ros2", ROS2_SUFFIXES[path.suffix], path.parent)
        else:
            with tempfile.TemporaryDirectory(prefix="dcbf-bag-") as tmp:
                yield BagFormat("ros2", ROS2_SUFFIXES[path.suffix], _bare_folder(path, Path(tmp)))
    else:
        raise ValueError(f"{path}: not a ROS bag (expected a .bag, .db3 or .mcap file, or a ROS 2 bag folder)")


def open_reader(fmt: BagFormat):
    """An opened ``rosbags.highlevel.AnyReader`` on the bag (close it, or use it as a context manager)."""
    highlevel, _, _, typesys = _rosbags()
    store = typesys.Stores.ROS1_NOETIC if fmt.ros == "ros1" else typesys.Stores.ROS2_HUMBLE
    try:
        reader = highlevel.AnyReader([fmt.folder], default_typestore=typesys.get_typestore(store))
        reader.open()
    except Exception as err:  # rosbags raises its own error types for unreadable bags
        raise ValueError(f"rosbags cannot read {fmt.folder}: {type(err).__name__}: {err}") from None
    return reader


def topic_types(reader) -> dict[str, str]:
    """Topic -> message type (e.g. 'sensor_msgs/msg/Image') of every topic in the bag."""
    return {topic: info.msgtype for topic, info in sorted(reader.topics.items())}


def require_topic(topics: dict[str, str], topic: str, types: Sequence[str], option: str, bag: Path) -> str:
    """``topic``'s type when the bag has it with one of ``types``; ValueError naming the bag's topics (and candidates) otherwise."""
    listing = ", ".join(f"{t} ({m})" for t, m in topics.items()) or "none"
    short = " or ".join(types)
    candidates = [t for t, m in topics.items() if m in types]
    hint = f"; topics of that type: {', '.join(candidates)} (pass one with {option})" if candidates else ""
    if topic not in topics:
        raise ValueError(f"{bag}: no topic {topic!r} for {option} ({short}){hint}. The bag's topics: {listing}")
    if topics[topic] not in types:
        raise ValueError(f"{bag}: topic {topic!r} for {option} is {topics[topic]}, expected {short}{hint}. The bag's topics: {listing}")
    return topics[topic]


def header_stamp_s(msg) -> float:
    """A message's header stamp, s."""
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def image_rgb(msg) -> np.ndarray:
    """A sensor_msgs Image or CompressedImage as uint8 RGB (rows, columns, 3); ValueError when it cannot be converted."""
    from rosbags.image import message_to_cvimage

    try:
        rgb = message_to_cvimage(msg, "rgb8")
    except Exception as err:  # rosbags-image raises its own types (unsupported encoding, bad data)
        what = getattr(msg, "encoding", None) or getattr(msg, "format", "?")
        raise ValueError(f"cannot convert the image ({what}) to RGB: {type(err).__name__}: {err}") from None
    if rgb is None or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"image converted to an array of shape {getattr(rgb, 'shape', None)}, not (rows, columns, 3)")
    return np.ascontiguousarray(rgb, dtype=np.uint8)


def odom_speed(msg) -> float:
    """nav_msgs/Odometry -> forward speed twist.twist.linear.x, m/s (in the child frame, the robot's)."""
    return float(msg.twist.twist.linear.x)


def cmd_velocity(msg) -> tuple[float, float]:
    """geometry_msgs Twist or TwistStamped -> (linear.x m/s, angular.z rad/s)."""
    twist = msg.twist if hasattr(msg, "header") else msg
    return float(twist.linear.x), float(twist.angular.z)


class BagCopy:
    """Writes a copy of an opened bag in its format: every message as read (``copy``), plus messages on new topics (``add_topic``, ``write``).

    Args:
        fmt: the input's format.
        reader: the opened input reader (its connections and type definitions are reused).
        path: the output (``fmt.output_path``); must not exist.
    """

    def __init__(self, fmt: BagFormat, reader, path: Path) -> None:
        _, rosbag1, rosbag2, _ = _rosbags()
        self.fmt, self.reader, self.path = fmt, reader, Path(path)
        if self.path.exists():
            raise ValueError(f"{self.path} exists already; choose another --out or remove it")
        if fmt.ros == "ros1":
            self.writer = rosbag1.Writer(self.path)
        else:
            plugin = rosbag2.StoragePlugin.MCAP if fmt.storage == "mcap" else rosbag2.StoragePlugin.SQLITE3
            self.writer = rosbag2.Writer(self.path, version=9, storage_plugin=plugin)
        self.writer.open()
        self._out: dict[int, Any] = {}
        for conn in reader.connections:
            self._out[conn.id] = self._like(conn, conn.topic)

    def _like(self, conn, topic: str):
        """A new output connection on ``topic`` with ``conn``'s type and definition."""
        msgdef, digest = conn.msgdef.data or None, conn.digest or None
        if self.fmt.ros == "ros1":
            ext = conn.ext
            return self.writer.add_connection(topic, conn.msgtype, typestore=self.reader.typestore, msgdef=msgdef, md5sum=digest,
                                              callerid=getattr(ext, "callerid", None), latching=getattr(ext, "latching", None))
        if msgdef is None or digest is None:
            msgdef = digest = None  # both from the bag's types, registered in the reader's typestore
        return self.writer.add_connection(topic, conn.msgtype, typestore=self.reader.typestore, msgdef=msgdef, rihs01=digest,
                                          serialization_format=conn.ext.serialization_format, offered_qos_profiles=conn.ext.offered_qos_profiles)

    def copy(self, conn, timestamp_ns: int, rawdata: bytes) -> None:
        """One input message, unchanged."""
        self.writer.write(self._out[conn.id], timestamp_ns, rawdata)

    def add_topic(self, like, topic: str):
        """A new topic with the type of the input connection ``like``; returns its handle for ``write``."""
        if any(c.topic == topic for c in self.reader.connections):
            raise ValueError(f"the bag already has a topic {topic!r}; name another output topic")
        return self._like(like, topic)

    def write(self, handle, timestamp_ns: int, msg) -> None:
        """A message object (of the reader's typestore) on a topic from ``add_topic``."""
        store = self.reader.typestore
        data = store.serialize_ros1(msg, handle.msgtype) if self.fmt.ros == "ros1" else store.serialize_cdr(msg, handle.msgtype)
        self.writer.write(handle, timestamp_ns, data)

    def close(self) -> None:
        self.writer.close()


def twist_like(store, template, linear_x: float, angular_z: float):
    """A message of ``template``'s type (Twist or TwistStamped; a TwistStamped keeps its header) with only linear.x and angular.z set."""
    types = store.types
    vec = types["geometry_msgs/msg/Vector3"]
    twist = types["geometry_msgs/msg/Twist"](linear=vec(x=float(linear_x), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=float(angular_z)))
    if hasattr(template, "header"):
        return types["geometry_msgs/msg/TwistStamped"](header=template.header, twist=twist)
    return twist

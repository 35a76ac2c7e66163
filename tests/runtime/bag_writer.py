"""Test bags written with rosbags itself (the library the replay reads with): camera, odometry and command messages at given times.

``write_bag(path, fmt, messages)`` writes ``Msg`` entries in the order given (each with its own receive time):
``fmt`` 'ros1' (a .bag file), 'sqlite3' or 'mcap' (a ROS 2 bag folder). ``recording`` builds the messages of a
regular run: at step k (stamp k T) an image, an odometry reading and a command.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

IMAGE, ODOM, CMD, OTHER = "/camera/image_raw", "/odom", "/cmd_vel", "/diagnostics_text"


@dataclass(frozen=True)
class Msg:
    """One message: ``kind`` 'image' | 'odom' | 'cmd' | 'other', header ``stamp_s``, receive time ``received_s``, and its value
    (RGB frame; speed m/s; (linear.x, angular.z); a string)."""

    kind: str
    stamp_s: float
    received_s: float
    value: object


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _header(store, stamp_s: float, frame_id: str = "base_link"):
    ns = _ns(stamp_s)
    time = store.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    header = store.types["std_msgs/msg/Header"]
    if "seq" in header.__dataclass_fields__:  # ROS 1
        return header(seq=0, stamp=time, frame_id=frame_id)
    return header(stamp=time, frame_id=frame_id)


def _vec(store, x=0.0, y=0.0, z=0.0):
    return store.types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def encode_image(store, rgb: np.ndarray, stamp_s: float, compressed: str | None):
    """sensor_msgs Image (bgr8: the usual camera encoding, so the reader must convert) or CompressedImage ('png' or 'jpeg')."""
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if compressed:
        ok, data = cv2.imencode(".png" if compressed == "png" else ".jpg", bgr)
        assert ok
        return store.types["sensor_msgs/msg/CompressedImage"](header=_header(store, stamp_s, "camera"), format=compressed, data=data.reshape(-1))
    h, w = rgb.shape[:2]
    return store.types["sensor_msgs/msg/Image"](header=_header(store, stamp_s, "camera"), height=h, width=w, encoding="bgr8", is_bigendian=0,
                                                step=3 * w, data=np.ascontiguousarray(bgr).reshape(-1))


def decoded(rgb: np.ndarray, compressed: str | None) -> np.ndarray:
    """The frame a reader gets back from ``encode_image`` (a JPEG is lossy)."""
    if compressed != "jpeg":
        return rgb
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _odometry(store, speed: float, stamp_s: float):
    T = store.types
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
        covariance=np.zeros(36))
    twist = T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](linear=_vec(store, speed), angular=_vec(store)), covariance=np.zeros(36))
    return T["nav_msgs/msg/Odometry"](header=_header(store, stamp_s, "odom"), child_frame_id="base_link", pose=pose, twist=twist)


def _command(store, value, stamp_s: float, stamped: bool):
    twist = store.types["geometry_msgs/msg/Twist"](linear=_vec(store, value[0]), angular=_vec(store, z=value[1]))
    return store.types["geometry_msgs/msg/TwistStamped"](header=_header(store, stamp_s), twist=twist) if stamped else twist


def write_bag(path: Path, fmt: str, messages: list[Msg], *, compressed: str | None = None, stamped_cmd: bool = False) -> Path:
    """Write ``messages`` into a new bag at ``path`` ('ros1': a .bag file; 'sqlite3' / 'mcap': a ROS 2 folder); returns ``path``."""
    ros1 = fmt == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    image_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    cmd_type = "geometry_msgs/msg/TwistStamped" if stamped_cmd else "geometry_msgs/msg/Twist"
    topics = {"image": (IMAGE + ("/compressed" if compressed else ""), image_type), "odom": (ODOM, "nav_msgs/msg/Odometry"),
              "cmd": (CMD, cmd_type), "other": (OTHER, "std_msgs/msg/String")}
    writer = Writer1(path) if ros1 else Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3)
    with writer:
        conns = {kind: writer.add_connection(topic, msgtype, typestore=store) for kind, (topic, msgtype) in topics.items()}
        for m in messages:
            if m.kind == "image":
                msg = encode_image(store, m.value, m.stamp_s, compressed)
            elif m.kind == "odom":
                msg = _odometry(store, m.value, m.stamp_s)
            elif m.kind == "cmd":
                msg = _command(store, m.value, m.stamp_s, stamped_cmd)
            else:
                msg = store.types["std_msgs/msg/String"](data=str(m.value))
            conn = conns[m.kind]
            data = store.serialize_ros1(msg, conn.msgtype) if ros1 else store.serialize_cdr(msg, conn.msgtype)
            writer.write(conn, _ns(m.received_s), data)
    return path


def recording(frames, speeds, commands, period: float = 0.1, t0: float = 100.0, latency: float = 0.002) -> list[Msg]:
    """A regular run: at step k (stamp t0 + k T) the image, then the odometry, then the command (each received
    ``latency`` after the one before, starting at its stamp): the step pairs command k with image k and odometry k."""
    out = []
    for k, (rgb, v, cmd) in enumerate(zip(frames, speeds, commands)):
        t = t0 + k * period
        out += [Msg("image", t, t + latency, rgb), Msg("odom", t, t + 2 * latency, float(v)), Msg("cmd", t, t + 3 * latency, tuple(cmd))]
        if k % 4 == 0:
            out.append(Msg("other", t, t + 4 * latency, f"step {k}"))  # a topic the filter does not read: copied all the same
    return out

"""A recorded ROS bag through the filter, offline: what it would have commanded on that run, and where it intervened.

``replay_bag(model, bag, out)`` (``python -m student_edge.run --model filter.onnx --bag RUN.mcap --out DIR``)
reads the camera (sensor_msgs/Image or CompressedImage), odometry (nav_msgs/Odometry) and nominal
command (geometry_msgs/Twist or TwistStamped) topics and writes into ``out``:

- ``commands.csv``: one row per control step: stamps, v, the Twist in and out, u_nom and u_safe
  (``u_nom_a``, ``u_nom_omega``, ``u_safe_a``, ``u_safe_omega``), whether the filter intervened, the
  fail-safe reason, the clamp warning and the step latency;
- ``{bag}_safe.bag`` or the ROS 2 folder ``{bag}_safe`` (the input's format and storage): every input
  message unchanged plus the filtered command on ``{cmd topic}_safe`` (``SAFE_TOPIC_SUFFIX``), of the
  input command's type (a TwistStamped keeps its header) at the input command's receive time, so it
  plays beside the original;
- ``commands.png``: u_nom against u_safe over time, interventions shaded, fail-safes marked;
- with ``video=True`` ``commands.mp4``: each step's camera frame with both commands drawn.

The commands. A Twist carries a speed, the filter an acceleration: with v the odometry's forward speed
(twist.twist.linear.x) and T the file's control period (``FilterSpec.control_period_s``),
u_nom = ((linear.x - v) / T, angular.z), and the filtered command goes out as linear.x = v + a_safe T,
angular.z = omega_safe (on a fail-safe without any odometry yet, linear.x = 0: stop). A filter that
changes nothing gives the input Twist back. A Twist asking for a jump in speed is a large u_nom
(0.5 m/s from rest is 5 m/s^2 at T = 0.1 s): the runtime clamps it into the training range (a warning,
counted as clamped) or, far beyond, brakes (``SafetyFilter``'s u_nom rule).

The steps. Each command message is one control step, taken in the order the bag received the messages
(as the robot would): its stamp is its header stamp (TwistStamped) or, for a plain Twist, which has no
header, the time the bag received it. The step takes, among the images and odometry received before
it, the one with the latest header stamp at or before the command's stamp, and calls
``SafetyFilter.step(rgb, v, u_nom, stamp_s=image header stamp)``: the runtime's time-based history,
gaps, stale frames and stamps going back are then exactly what the runtime says they are (a command
faster than the camera repeats a frame, which the runtime allows for ``max_stale_s``). A step with no
such image or odometry, or an image that cannot be converted, brakes with that reason
(``SafetyFilter.brake``).

An intervention is a step whose u_safe differs from u_nom by more than ``INTERVENE_TOL`` (as the
world's ONNX adapter counts them), fail-safes included. The latency is that of ``SafetyFilter.step``
alone (crop, resize, history, inference), not of reading or decoding the bag.

Imports numpy, OpenCV, onnxruntime (through the runtime) and, lazily, rosbags (``student_edge.bag``) and
matplotlib (``commands.png``): the ``ros`` extra, ``pip install "dcbf[ros]"``.
"""

from __future__ import annotations

import csv
import math
import re
import textwrap
import time
import warnings
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from student_edge import bag as rosbag
from student_edge.overlay import draw_commands
from student_edge.runtime import FailSafeWarning, FilterSpec, InputWarning, SafetyFilter

DEFAULT_IMAGE_TOPIC = "/camera/image_raw"
DEFAULT_ODOM_TOPIC = "/odom"
DEFAULT_CMD_TOPIC = "/cmd_vel"
SAFE_TOPIC_SUFFIX = "_safe"
"""The filtered command's topic is the nominal command's topic with this suffix."""
INTERVENE_TOL = 1e-4
"""The filter intervened when max |u_safe - u_nom| exceeds this, m/s^2 or rad/s (the world's ONNX adapter's tolerance)."""
IMAGE_BUFFER = 64
"""Received images kept to pick a step's frame from (the newest ones; a late image older than these is not used)."""
ODOM_BUFFER = 256
"""Received odometry messages kept likewise."""
VIDEO_MIN_WIDTH = 480
"""Camera frames narrower than this are scaled up in the video (the commands' text needs the room), px."""
COLUMNS = ("step", "received_s", "stamp_s", "image_stamp_s", "odom_stamp_s", "v_mps", "cmd_linear_x", "cmd_angular_z",
           "u_nom_a", "u_nom_omega", "u_safe_a", "u_safe_omega", "safe_linear_x", "safe_angular_z", "intervened", "clamped",
           "fail_safe", "warning", "latency_ms")
"""commands.csv's columns: times in s (bag clock), v and linear.x in m/s, a in m/s^2, omega and angular.z in rad/s."""


@dataclass(frozen=True)
class Topics:
    """The bag's topics the filter reads."""

    image: str = DEFAULT_IMAGE_TOPIC
    """sensor_msgs/Image or sensor_msgs/CompressedImage: the camera."""
    odom: str = DEFAULT_ODOM_TOPIC
    """nav_msgs/Odometry: the forward speed v = twist.twist.linear.x."""
    cmd: str = DEFAULT_CMD_TOPIC
    """geometry_msgs/Twist or TwistStamped: the nominal command, one control step per message."""


@dataclass(frozen=True)
class ReplayResult:
    """What ``replay_bag`` wrote and found."""

    out: Path
    csv: Path
    bag: Path
    png: Path
    video: Path | None
    rows: list[dict] = field(repr=False)
    """One dict per control step, keys ``COLUMNS`` (floats unrounded; fail_safe and warning None when there was none)."""
    summary: str = ""


def fail_safe_kind(reason: str) -> str:
    """A fail-safe reason without its numbers, for counting ('frame gap 0.200 s outside ...' -> 'frame gap')."""
    head = re.split(r"[\d(:;\[]", reason, maxsplit=1)[0].strip(" ,")
    return head or reason


def summarize(rows: Sequence[dict]) -> str:
    """The summary line: steps, interventions, clamped commands, fail-safes by reason, step latency p50/p95."""
    n = len(rows)
    if n == 0:
        return "0 control steps (no command messages on the command topic)"
    interventions = sum(r["intervened"] for r in rows)
    clamped = sum(r["clamped"] for r in rows)
    kinds = Counter(fail_safe_kind(r["fail_safe"]) for r in rows if r["fail_safe"])
    fails = sum(kinds.values())
    by_reason = f" ({', '.join(f'{k}: {c}' for k, c in kinds.most_common())})" if kinds else ""
    lat = np.array([r["latency_ms"] for r in rows if math.isfinite(r["latency_ms"])])
    latency = f"p50 {np.percentile(lat, 50):.3f} ms, p95 {np.percentile(lat, 95):.3f} ms" if lat.size else "not measured (no step ran)"
    return (f"{n} steps: {interventions} interventions, {clamped} with u_nom clamped into the training range, "
            f"{fails} fail-safes{by_reason}; SafetyFilter.step latency {latency}")


def _latest(buffer: deque, stamp: float):
    """The entry with the latest stamp at or before ``stamp`` (the later received on a tie), or None."""
    best = None
    for entry in buffer:
        if entry[0] <= stamp and (best is None or entry[0] >= best[0]):
            best = entry
    return best


def draw_frame(rgb: np.ndarray, u_nom: np.ndarray, u_safe: np.ndarray, spec: FilterSpec, caption: str = "") -> np.ndarray:
    """``rgb`` with both commands (``overlay.draw_commands``, the file's box) and a top-left caption on a dark box."""
    img = draw_commands(rgb, u_nom, u_safe, spec.a_min, spec.a_max, spec.omega_max)
    if caption:
        (tw, th), _ = cv2.getTextSize(caption, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
        cv2.rectangle(img, (2, 2), (10 + tw, 10 + th), (20, 20, 20), cv2.FILLED)
        cv2.putText(img, caption, (6, 6 + th), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return img


class _Video:
    """commands.mp4 (OpenCV's mp4v writer, in opencv-python-headless): each step's frame with both commands, one size throughout."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps, self.writer, self.size, self.frames = path, fps, None, None, 0

    def add(self, rgb: np.ndarray) -> None:
        if self.writer is None:
            h, w = rgb.shape[:2]
            scale = max(1.0, VIDEO_MIN_WIDTH / w)
            self.size = (int(round(w * scale)) // 2 * 2, int(round(h * scale)) // 2 * 2)
            self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, self.size)
            if not self.writer.isOpened():
                raise ValueError(f"OpenCV cannot write {self.path}")
        if (rgb.shape[1], rgb.shape[0]) != self.size:
            rgb = cv2.resize(rgb, self.size, interpolation=cv2.INTER_NEAREST)
        self.writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()


def write_csv(rows: Sequence[dict], path: Path) -> Path:
    """``rows`` as commands.csv (floats as repr, so they read back exactly; no fail-safe or warning: an empty cell)."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if r[k] is None else repr(r[k]) if isinstance(r[k], float) else int(r[k]) if isinstance(r[k], bool) else r[k]) for k in COLUMNS})
    return path


def plot_commands(rows: Sequence[dict], path: Path, title: str = "") -> Path:
    """commands.png: a, omega and the forward speed command over time, u_nom (grey) against u_safe (orange);
    interventions shaded, fail-safes marked with red crosses."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = rows[0]["stamp_s"] if rows else 0.0
    t = np.array([r["stamp_s"] - t0 for r in rows])
    col = {k: np.array([float(r[k]) for r in rows]) for k in ("u_nom_a", "u_nom_omega", "u_safe_a", "u_safe_omega", "cmd_linear_x", "safe_linear_x", "v_mps")}
    intervened = np.array([bool(r["intervened"]) for r in rows])
    failed = np.array([r["fail_safe"] is not None for r in rows])
    fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True)
    panels = [("u_nom_a", "u_safe_a", "a, m/s$^2$"), ("u_nom_omega", "u_safe_omega", "omega, rad/s"), ("cmd_linear_x", "safe_linear_x", "linear.x, m/s")]
    for ax, (nom, safe, label) in zip(axes, panels):
        if intervened.any():
            ax.fill_between(t, 0, 1, where=intervened, step="mid", transform=ax.get_xaxis_transform(), color="tab:orange", alpha=0.15, lw=0,
                            label="intervened")
        ax.step(t, col[nom], where="post", color="grey", lw=1.2, label="nominal")
        ax.step(t, col[safe], where="post", color="tab:orange", lw=1.4, label="filtered")
        if failed.any():
            ax.plot(t[failed], col[safe][failed], "x", color="tab:red", ms=6, label="fail-safe")
        ax.set_ylabel(label)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(alpha=0.3)
    axes[2].plot(t, col["v_mps"], color="tab:blue", lw=0.8, alpha=0.7, label="odometry v")
    axes[0].legend(loc="upper right", fontsize=8, ncol=4)
    axes[2].legend(loc="upper right", fontsize=8, ncol=5)
    axes[2].set_xlabel("time since the first command, s")
    if title:
        axes[0].set_title("\n".join(textwrap.wrap(title, 130)), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def replay_bag(
    model: str | Path,
    bag: str | Path,
    out: str | Path,
    *,
    topics: Topics = Topics(),
    video: bool = False,
    camera_hfov_deg: float | None = None,
    providers: Sequence[str] | None = None,
    threads: int = 1,
) -> ReplayResult:
    """Run the filter ``model`` over the recording ``bag`` and write commands.csv, the output bag, commands.png
    (and commands.mp4 with ``video``) into ``out`` (see the module docstring). ValueError on start-up errors: the
    model, an unreadable bag, a missing topic (naming the bag's topics), an output bag that exists already."""
    out = Path(out)
    bag = Path(bag)
    safety_filter = SafetyFilter(model, providers, threads=threads, camera_hfov_deg=camera_hfov_deg)
    spec = safety_filter.spec
    period = spec.control_period_s
    with rosbag.bag_format(bag) as fmt:
        reader = rosbag.open_reader(fmt)
        try:
            types = rosbag.topic_types(reader)
            rosbag.require_topic(types, topics.image, rosbag.IMAGE_TYPES, "--image-topic", bag)
            rosbag.require_topic(types, topics.odom, rosbag.ODOM_TYPES, "--odom-topic", bag)
            rosbag.require_topic(types, topics.cmd, rosbag.CMD_TYPES, "--cmd-topic", bag)
            out.mkdir(parents=True, exist_ok=True)
            name = (bag.stem if bag.is_file() else bag.name) + SAFE_TOPIC_SUFFIX
            copy = rosbag.BagCopy(fmt, reader, fmt.output_path(out, name))
            try:
                cmd_conn = next(c for c in reader.connections if c.topic == topics.cmd)
                safe_topic = copy.add_topic(cmd_conn, topics.cmd + SAFE_TOPIC_SUFFIX)
                film = _Video(out / "commands.mp4", 1.0 / period) if video else None
                try:
                    rows = _run(safety_filter, reader, copy, safe_topic, topics, film)
                finally:
                    if film is not None:
                        film.close()
            finally:
                copy.close()
        finally:
            reader.close()
    csv_path = write_csv(rows, out / "commands.csv")
    line = summarize(rows)
    png = plot_commands(rows, out / "commands.png", title=f"{bag.name} through {Path(model).name}: {line}")
    return ReplayResult(out, csv_path, copy.path, png, film.path if film is not None and film.frames else None, rows, line)


def _run(safety_filter: SafetyFilter, reader, copy, safe_topic, topics: Topics, film: _Video | None) -> list[dict]:
    """The control loop over the bag in receive order (module docstring), copying every message into ``copy``."""
    images: deque = deque(maxlen=IMAGE_BUFFER)  # [header stamp s, message, decoded RGB or its error (None until used)]
    odoms: deque = deque(maxlen=ODOM_BUFFER)  # (header stamp s, speed m/s)
    rows: list[dict] = []
    wanted = {topics.image, topics.odom, topics.cmd}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FailSafeWarning)  # each row names the reason instead
        warnings.simplefilter("ignore", InputWarning)
        for conn, t_ns, raw in reader.messages():
            copy.copy(conn, t_ns, raw)
            if conn.topic not in wanted:
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == topics.image:
                images.append([rosbag.header_stamp_s(msg), msg, None])
            elif conn.topic == topics.odom:
                odoms.append((rosbag.header_stamp_s(msg), rosbag.odom_speed(msg)))
            else:
                row, rgb = _control_step(safety_filter, msg, t_ns, images, odoms, len(rows))
                rows.append(row)
                copy.write(safe_topic, t_ns, rosbag.twist_like(reader.typestore, msg, row["safe_linear_x"], row["safe_angular_z"]))
                if film is not None and rgb is not None:
                    reason = row["fail_safe"]
                    caption = f"t={row['stamp_s']:.2f}s v={row['v_mps']:.2f}" + (f"  FAIL-SAFE: {fail_safe_kind(reason)}" if reason else "")
                    film.add(draw_frame(rgb, np.array([row["u_nom_a"], row["u_nom_omega"]]), np.array([row["u_safe_a"], row["u_safe_omega"]]), safety_filter.spec, caption))
    return rows


def _control_step(safety_filter: SafetyFilter, msg, t_ns: int, images: deque, odoms: deque, index: int) -> tuple[dict, np.ndarray | None]:
    """One command message -> its row of commands.csv (and the RGB frame it used, for the video)."""
    period = safety_filter.spec.control_period_s
    received = t_ns * 1e-9
    stamp = rosbag.header_stamp_s(msg) if hasattr(msg, "header") else received  # a plain Twist has no header
    linear_x, angular_z = rosbag.cmd_velocity(msg)
    image, odom = _latest(images, stamp), _latest(odoms, stamp)
    v = odom[1] if odom is not None else math.nan
    u_nom = np.array([(linear_x - v) / period, angular_z])
    rgb, latency = None, math.nan
    if image is not None and image[2] is None:
        try:
            image[2] = rosbag.image_rgb(image[1])
        except ValueError as err:
            image[2] = str(err)
    if image is None:
        u = safety_filter.brake(f"no image at or before the command's stamp {stamp:.3f} s")
    elif odom is None:
        u = safety_filter.brake(f"no odometry at or before the command's stamp {stamp:.3f} s")
    elif isinstance(image[2], str):
        u = safety_filter.brake(image[2])
    else:
        rgb = image[2]
        t0 = time.perf_counter()
        try:
            u = safety_filter.step(rgb, v, u_nom, stamp_s=image[0])
        except Exception as err:  # step does not raise; this is the pattern for any loop's own code
            u = safety_filter.brake(f"{type(err).__name__}: {err}")
        latency = 1e3 * (time.perf_counter() - t0)
    reason, note = safety_filter.last_fail_safe, safety_filter.last_warning
    finite = bool(np.isfinite(u_nom).all())
    row = {
        "step": index,
        "received_s": received,
        "stamp_s": stamp,
        "image_stamp_s": image[0] if image is not None else math.nan,
        "odom_stamp_s": odom[0] if odom is not None else math.nan,
        "v_mps": v,
        "cmd_linear_x": linear_x,
        "cmd_angular_z": angular_z,
        "u_nom_a": float(u_nom[0]),
        "u_nom_omega": float(u_nom[1]),
        "u_safe_a": float(u[0]),
        "u_safe_omega": float(u[1]),
        "safe_linear_x": v + float(u[0]) * period if math.isfinite(v) else 0.0,
        "safe_angular_z": float(u[1]),
        "intervened": bool(np.max(np.abs(u - u_nom)) > INTERVENE_TOL) if finite else True,
        "clamped": note is not None and "u_nom" in note,
        "fail_safe": reason,
        "warning": note,
        "latency_ms": latency,
    }
    return row, rgb

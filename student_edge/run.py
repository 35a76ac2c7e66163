"""The robot script: stream a video file, a camera or a recorded ROS bag through an exported filter (no ROS install, no simulator).

  python -m student_edge.run --model filter.onnx --video in.mp4
  python -m student_edge.run --model filter.onnx --camera 0 --camera-hfov 120 --steps 300 --u-nom 0.5,0.0 --speed 0.4
  python -m student_edge.run --model filter.onnx --video in.mp4 --commands nominal.csv
  python -m student_edge.run --model filter.onnx --bag RUN.mcap --out replay/ --video
  python -m student_edge.run --model filter.onnx --bag run.bag --image-topic /camera/image_raw/compressed --cmd-topic /nav/cmd_vel --out replay/

A ROS bag (--bag: ROS 1 .bag, ROS 2 .db3 or .mcap, or a ROS 2 bag folder; needs pip install "dcbf[ros]")
is replayed offline (student_edge.replay): each message on --cmd-topic (geometry_msgs/Twist or
TwistStamped) is one control step, with the image (--image-topic: sensor_msgs/Image or CompressedImage)
and odometry (--odom-topic: nav_msgs/Odometry, v = twist.twist.linear.x) received before it whose
header stamps are the latest at or before the command's stamp (its header stamp; a plain Twist has no
header, so the time the bag received it). The Twist becomes the filter's acceleration command
u_nom = ((linear.x - v) / T, angular.z), T the file's control period, and the filtered command goes
out as a Twist with linear.x = v + a_safe T, angular.z = omega_safe. --out DIR gets commands.csv,
a copy of the bag with the filtered command on <cmd-topic>_safe, commands.png and, with --video (no
file name after it), commands.mp4; a summary line ends the run.

Frames of any size are cropped to the model's view (``SafetyFilter``: by default the camera's
horizontal field of view is taken to be the model's, so only the aspect ratio is cropped;
``--camera-hfov DEG`` crops a wider camera to the model's field of view); what it does is
printed once. One frame per control step (the file's ``control_period_s``), stamped with its
capture time: a video is sampled at that period by its own frame times (``CAP_PROP_POS_MSEC``);
a camera is paced to it, with the driver's buffer stamp where it gives one (else the time the
frame was grabbed). The nominal command and the wheel speed are constants (``--u-nom A,OMEGA``,
``--speed V``) or come from a CSV file with a header row and columns ``a`` (m/s^2), ``omega``
(rad/s) and optionally ``speed`` (m/s), one row per control step (the stream stops when either
runs out; a cell that is not a number is NaN for that step).

The loop never stops commanding: any error in a step (a bad frame, a NaN, an exception) gives
the fail-safe command (the file's braking command) with its reason on that step's line, and
the loop goes on; only start-up errors (the model file, the video or camera, the CSV file)
exit, with status 2. Each step prints the nominal and the safe command and the latency of
``SafetyFilter.step`` (crop, resize, history, inference); the end prints the p50/p99 latency.
Imports only numpy, onnxruntime, OpenCV and the standard library, like ``student_edge.runtime``; the --bag
path also imports rosbags and matplotlib, lazily (the ``ros`` extra).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from student_edge.replay import DEFAULT_CMD_TOPIC, DEFAULT_IMAGE_TOPIC, DEFAULT_ODOM_TOPIC, Topics, replay_bag
from student_edge.runtime import FailSafeWarning, InputWarning, SafetyFilter


def _pair(text: str) -> tuple[float, float]:
    try:
        a, omega = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A,OMEGA (two numbers), got {text!r}") from None
    return a, omega


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m student_edge.run", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, help="the filter file written by `dcbf export`")
    parser.add_argument("--video", nargs="?", const=True, default=None, metavar="FILE",
                        help="a video file to stream (any format OpenCV reads); with --bag, no FILE: also write OUT/commands.mp4")
    parser.add_argument("--camera", type=int, help="camera index for cv2.VideoCapture")
    parser.add_argument("--bag", help="a ROS bag to replay offline: a ROS 1 .bag, a ROS 2 .db3 or .mcap file, or a ROS 2 bag folder")
    parser.add_argument("--out", metavar="DIR", help="with --bag: where commands.csv, the bag with the filtered command, commands.png (and commands.mp4) go")
    parser.add_argument("--image-topic", default=DEFAULT_IMAGE_TOPIC, help=f"with --bag: sensor_msgs/Image or CompressedImage topic (default {DEFAULT_IMAGE_TOPIC})")
    parser.add_argument("--odom-topic", default=DEFAULT_ODOM_TOPIC, help=f"with --bag: nav_msgs/Odometry topic, v = twist.twist.linear.x (default {DEFAULT_ODOM_TOPIC})")
    parser.add_argument("--cmd-topic", default=DEFAULT_CMD_TOPIC,
                        help=f"with --bag: geometry_msgs/Twist or TwistStamped nominal command, one control step per message; "
                             f"a_nom = (linear.x - v) / T, out: linear.x = v + a_safe T, angular.z = omega_safe (default {DEFAULT_CMD_TOPIC})")
    parser.add_argument("--camera-hfov", type=float, default=None, metavar="DEG",
                        help="the camera's horizontal field of view, degrees: frames are cropped to the model's (default: assume it is the model's)")
    parser.add_argument("--u-nom", type=_pair, default=(0.5, 0.0), help="constant nominal command A,OMEGA (m/s^2, rad/s; default 0.5,0.0)")
    parser.add_argument("--speed", type=float, default=0.5, help="constant wheel speed, m/s (default 0.5)")
    parser.add_argument("--commands", help="CSV with columns a, omega [, speed], one row per control step (overrides --u-nom/--speed)")
    parser.add_argument("--steps", type=int, default=None, help="stop after this many control steps (default: end of video / commands; camera: Ctrl-C)")
    parser.add_argument("--providers", default=None, help="onnxruntime execution providers, comma-separated (default CPUExecutionProvider)")
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime intra-op threads (default 1)")
    parser.add_argument("--quiet", action="store_true", help="print only the summary")
    parser.add_argument("--json", default=None, help="also write the per-step commands and latencies here (JSON)")
    return parser


def _cell(text: str | None) -> float:
    """A CSV cell as a number; NaN when it is not one (that step then brakes, the stream goes on)."""
    try:
        return float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def read_commands(path: str | Path) -> list[tuple[float, float, float | None]]:
    """(a, omega, speed or None) per control step from a CSV with a header row; ValueError on a file without the columns or rows."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            columns = set(reader.fieldnames or ())
            if not {"a", "omega"} <= columns:
                raise ValueError(f"{path}: the header must name columns a and omega (and optionally speed), got {sorted(columns)}")
            rows = [(_cell(row["a"]), _cell(row["omega"]), _cell(row["speed"]) if "speed" in columns else None) for row in reader]
    except OSError as err:
        raise ValueError(f"cannot read the commands file {path}: {err}") from None
    if not rows:
        raise ValueError(f"{path}: no command rows")
    return rows


def _opened(cap: cv2.VideoCapture, what: str) -> cv2.VideoCapture:
    if not cap.isOpened():
        raise ValueError(f"OpenCV cannot open {what}")
    return cap


def video_frames(path: str | Path, period_s: float) -> Iterator[tuple[float, np.ndarray]]:
    """(stamp s, RGB frame) of a video file, one per control period by the file's own frame times.

    The stamp is the frame's presentation time (``CAP_PROP_POS_MSEC``), or index / fps where the
    container gives none. Opens the file now (ValueError when OpenCV cannot), reads it lazily.
    """
    cap = _opened(cv2.VideoCapture(str(path)), f"the video {path}")
    fps = cap.get(cv2.CAP_PROP_FPS)
    fps = fps if fps and np.isfinite(fps) and fps > 0 else 1.0 / period_s
    return _sampled(cap, fps, period_s)


def _sampled(cap: cv2.VideoCapture, fps: float, period_s: float) -> Iterator[tuple[float, np.ndarray]]:
    try:
        index, next_tick, last = 0, 0.0, -math.inf
        while True:
            ok, bgr = cap.read()
            if not ok:
                return
            msec = cap.get(cv2.CAP_PROP_POS_MSEC)
            t = msec / 1e3 if np.isfinite(msec) and msec / 1e3 > last else index / fps  # a container without times
            index, last = index + 1, t
            if t + 1e-6 >= next_tick:  # the first frame at or after each control tick k * period
                next_tick = (np.floor((t + 1e-6) / period_s) + 1.0) * period_s
                yield t, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def camera_frames(index: int, period_s: float) -> Iterator[tuple[float, np.ndarray | None]]:
    """(stamp s, RGB frame or None when the read failed), paced to one per control period.

    The stamp is the driver's buffer time (``CAP_PROP_POS_MSEC``, V4L2's capture stamp) when the
    first frame has one, else ``time.monotonic()`` right after the grab (before decoding), so a
    buffered frame keeps its own time. A late step does not start a catch-up burst: the next tick
    is a period after the late one. Opens the camera now (ValueError when OpenCV cannot).
    """
    cap = _opened(cv2.VideoCapture(index), f"camera {index}")
    return _paced(cap, period_s)


def _paced(cap: cv2.VideoCapture, period_s: float) -> Iterator[tuple[float, np.ndarray | None]]:
    try:
        next_tick, driver_stamps = time.monotonic(), None
        while True:
            frame, stamp = None, time.monotonic()
            try:
                if cap.grab():
                    stamp = time.monotonic()
                    msec = cap.get(cv2.CAP_PROP_POS_MSEC)
                    if driver_stamps is None:
                        driver_stamps = bool(np.isfinite(msec) and msec > 0.0)
                    stamp = msec / 1e3 if driver_stamps else stamp
                    ok, bgr = cap.retrieve()
                    frame = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if ok else None
            except cv2.error:
                frame = None  # the filter brakes on a missing frame, naming it
            yield stamp, frame
            next_tick = max(next_tick + period_s, time.monotonic())
            time.sleep(max(0.0, next_tick - time.monotonic()))
    finally:
        cap.release()


def stream(safety_filter: SafetyFilter, frames, commands, steps: int | None, *, quiet: bool, out=None) -> dict:
    """Run the filter over (stamp, frame) pairs and (a, omega, speed) commands; returns the log (latencies in ms).

    Every step commands: an exception anywhere in it gives ``safety_filter.brake(reason)``. The crop the
    filter chose is printed once per camera frame size.
    """
    out = out if out is not None else sys.stdout  # looked up now, not at import (tests and callers redirect it)
    log: dict = {"step": [], "stamp_s": [], "u_nom": [], "u_safe": [], "latency_ms": [], "fail_safe": [], "warning": []}
    shown = None
    with warnings.catch_warnings(), contextlib.suppress(KeyboardInterrupt):  # Ctrl-C ends a camera stream
        warnings.simplefilter("ignore", FailSafeWarning)  # each step's line names the reason instead
        warnings.simplefilter("ignore", InputWarning)
        for k, ((stamp, frame), (a, omega, speed)) in enumerate(zip(frames, commands)):
            if steps is not None and k >= steps:
                break
            t0 = time.perf_counter()
            try:
                u = safety_filter.step(frame, speed, (a, omega), stamp_s=stamp)
            except Exception as err:  # step does not raise; this is the pattern for any loop's own code
                u = safety_filter.brake(f"{type(err).__name__}: {err}")
            ms = 1e3 * (time.perf_counter() - t0)
            reason, note = safety_filter.last_fail_safe, safety_filter.last_warning
            for key, value in zip(log, (k, stamp, [a, omega], u.tolist(), ms, reason, note)):
                log[key].append(value)
            crop = safety_filter.crop
            if crop is not None and crop != shown and not quiet:
                print(crop.describe(safety_filter.spec), file=out)
                shown = crop
            if not quiet:
                tail = (f"  FAIL-SAFE: {reason}" if reason else "") + (f"  ({note})" if note else "")
                print(f"step {k:5d} t={stamp:8.3f}s u_nom=({a:+.3f}, {omega:+.3f}) u_safe=({u[0]:+.3f}, {u[1]:+.3f}) {ms:6.3f} ms{tail}", file=out)
    return log


def summary(log: dict) -> str:
    n = len(log["step"])
    if n == 0:
        return "no control steps ran (empty video or command file)"
    lat = np.asarray(log["latency_ms"])
    fails = sum(r is not None for r in log["fail_safe"])
    clamped = sum(w is not None for w in log["warning"])
    return f"{n} steps: SafetyFilter.step latency p50 {np.percentile(lat, 50):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms; fail-safes {fails}, clamped inputs {clamped}"


def _constant(a: float, omega: float, speed: float) -> Iterator[tuple[float, float, float]]:
    while True:
        yield a, omega, speed


def _source_errors(args) -> str | None:
    """Why the source options do not name exactly one source (a video file, a camera or a bag), or None."""
    video_file = isinstance(args.video, str)
    sources = [name for name, given in (("--video FILE", video_file), ("--camera", args.camera is not None), ("--bag", args.bag is not None)) if given]
    if len(sources) != 1:
        return f"give exactly one of --video FILE, --camera, --bag (got {', '.join(sources) or 'none'})"
    if args.bag is None and (args.video is True or args.out is not None):
        return "--out and --video without a file name go with --bag"
    if args.bag is not None and args.out is None:
        return "--bag needs --out DIR (where commands.csv, the filtered bag and the plots go)"
    return None


def run_bag(args) -> int:
    """The --bag path: ``replay_bag`` and its summary; start-up errors (the model, the bag, a missing topic) exit 2."""
    providers = [p.strip() for p in args.providers.split(",")] if args.providers else None
    topics = Topics(image=args.image_topic, odom=args.odom_topic, cmd=args.cmd_topic)
    try:
        result = replay_bag(args.model, args.bag, args.out, topics=topics, video=bool(args.video), camera_hfov_deg=args.camera_hfov,
                            providers=providers, threads=args.threads)
    except ValueError as err:
        print(f"student_edge.run: error: {err}", file=sys.stderr)
        return 2
    if not args.quiet:
        for path in (result.csv, result.bag, result.png, result.video):
            if path is not None:
                print(f"wrote {path}")
    print(result.summary)
    if args.json:
        Path(args.json).write_text(json.dumps(result.rows))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    problem = _source_errors(args)
    if problem:
        parser.error(problem)
    if args.bag is not None:
        return run_bag(args)
    try:
        providers = [p.strip() for p in args.providers.split(",")] if args.providers else None
        safety_filter = SafetyFilter(args.model, providers, threads=args.threads, camera_hfov_deg=args.camera_hfov)
        period = safety_filter.spec.control_period_s
        if args.commands:
            commands = [(a, w, args.speed if v is None else v) for a, w, v in read_commands(args.commands)]
        else:
            commands = _constant(args.u_nom[0], args.u_nom[1], args.speed)
        frames = video_frames(args.video, period) if args.video is not None else camera_frames(args.camera, period)
        if not args.quiet:
            s = safety_filter.spec
            print(f"{args.model}: {s.image_width}x{s.image_height} px at {s.fov_deg:g} deg, stride {s.history_stride} x {s.control_period_s:g} s, "
                  f"v_max {s.v_max:g} m/s, head {s.head}, trained={s.trained}, safe action (a={s.a_min:g}, omega=0)")
    except ValueError as err:  # start-up errors only: from here on every step commands
        print(f"student_edge.run: error: {err}", file=sys.stderr)
        return 2
    log = stream(safety_filter, frames, commands, args.steps, quiet=args.quiet)
    print(summary(log))
    if args.json:
        Path(args.json).write_text(json.dumps(log))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The robot script: stream a video file or a camera through an exported filter (no ROS, no simulator).

  python -m student_edge.run --model filter.onnx --video in.mp4
  python -m student_edge.run --model filter.onnx --camera 0 --steps 300 --u-nom 0.5,0.0 --speed 0.4
  python -m student_edge.run --model filter.onnx --video in.mp4 --commands nominal.csv

One frame per control step (the file's ``control_period_s``): a video is sampled at that
period by its own frame times; a camera is paced to it. The nominal command and the wheel
speed are constants (``--u-nom A,OMEGA``, ``--speed V``) or come from a CSV file with a
header row and columns ``a`` (m/s^2), ``omega`` (rad/s) and optionally ``speed`` (m/s),
one row per control step (the stream stops when either runs out). Each step prints the
nominal and the safe command and the latency of ``SafetyFilter.step`` (resize, history,
inference); the end prints the p50/p99 latency. Imports only numpy, onnxruntime, OpenCV
and the standard library, like ``student_edge.runtime``.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from student_edge.runtime import FailSafeWarning, SafetyFilter


def _pair(text: str) -> tuple[float, float]:
    try:
        a, omega = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A,OMEGA (two numbers), got {text!r}") from None
    return a, omega


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m student_edge.run", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, help="the filter file written by `dcbf export`")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--video", help="a video file (any format OpenCV reads)")
    source.add_argument("--camera", type=int, help="camera index for cv2.VideoCapture")
    parser.add_argument("--u-nom", type=_pair, default=(0.5, 0.0), help="constant nominal command A,OMEGA (m/s^2, rad/s; default 0.5,0.0)")
    parser.add_argument("--speed", type=float, default=0.5, help="constant wheel speed, m/s (default 0.5)")
    parser.add_argument("--commands", help="CSV with columns a, omega [, speed], one row per control step (overrides --u-nom/--speed)")
    parser.add_argument("--steps", type=int, default=None, help="stop after this many control steps (default: end of video / commands; camera: Ctrl-C)")
    parser.add_argument("--providers", default=None, help="onnxruntime execution providers, comma-separated (default CPUExecutionProvider)")
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime intra-op threads (default 1)")
    parser.add_argument("--quiet", action="store_true", help="print only the summary")
    parser.add_argument("--json", default=None, help="also write the per-step commands and latencies here (JSON)")
    return parser


def read_commands(path: str | Path) -> list[tuple[float, float, float | None]]:
    """(a, omega, speed or None) per control step from a CSV with a header row; ValueError on a malformed file."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        columns = set(reader.fieldnames or ())
        if not {"a", "omega"} <= columns:
            raise ValueError(f"{path}: the header must name columns a and omega (and optionally speed), got {sorted(columns)}")
        rows = []
        for i, row in enumerate(reader, start=2):
            try:
                rows.append((float(row["a"]), float(row["omega"]), float(row["speed"]) if "speed" in columns else None))
            except (TypeError, ValueError):
                raise ValueError(f"{path}:{i}: expected numbers, got {row}") from None
    if not rows:
        raise ValueError(f"{path}: no command rows")
    return rows


def video_frames(path: str | Path, period_s: float) -> Iterator[tuple[float, np.ndarray]]:
    """(stamp s, RGB frame) of a video file, one per control period by the video's own frame times."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"OpenCV cannot open the video {path}")
    fps = cap.get(cv2.CAP_PROP_FPS)
    fps = fps if fps and np.isfinite(fps) and fps > 0 else 1.0 / period_s
    try:
        index, next_tick = 0, 0.0
        while True:
            ok, bgr = cap.read()
            if not ok:
                return
            t = index / fps
            index += 1
            if t + 1e-6 >= next_tick:  # the first frame at or after each control tick k * period
                next_tick = (np.floor((t + 1e-6) / period_s) + 1.0) * period_s
                yield t, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def camera_frames(index: int, period_s: float) -> Iterator[tuple[float, np.ndarray | None]]:
    """(monotonic stamp s, RGB frame or None when the read failed), paced to one per control period."""
    cap = cv2.VideoCapture(index)
    if not cap.isOpened():
        raise ValueError(f"OpenCV cannot open camera {index}")
    try:
        next_tick = time.monotonic()
        while True:
            ok, bgr = cap.read()
            stamp = time.monotonic()
            yield stamp, (cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if ok else None)
            next_tick += period_s
            time.sleep(max(0.0, next_tick - time.monotonic()))
    finally:
        cap.release()


def stream(safety_filter: SafetyFilter, frames, commands, steps: int | None, *, quiet: bool, out=sys.stdout) -> dict:
    """Run the filter over (stamp, frame) pairs and (a, omega, speed) commands; returns the log (latencies in ms)."""
    log: dict = {"step": [], "stamp_s": [], "u_nom": [], "u_safe": [], "latency_ms": [], "fail_safe": []}
    with warnings.catch_warnings(), contextlib.suppress(KeyboardInterrupt):  # Ctrl-C ends a camera stream
        warnings.simplefilter("ignore", FailSafeWarning)  # each step's line names the reason instead
        for k, ((stamp, frame), (a, omega, speed)) in enumerate(zip(frames, commands)):
            if steps is not None and k >= steps:
                break
            t0 = time.perf_counter()
            u = safety_filter.step(frame, speed, (a, omega), stamp_s=stamp)
            ms = 1e3 * (time.perf_counter() - t0)
            reason = safety_filter.last_fail_safe
            for key, value in zip(log, (k, stamp, [a, omega], u.tolist(), ms, reason)):
                log[key].append(value)
            if not quiet:
                note = f"  FAIL-SAFE: {reason}" if reason else ""
                print(f"step {k:5d} t={stamp:8.3f}s u_nom=({a:+.3f}, {omega:+.3f}) u_safe=({u[0]:+.3f}, {u[1]:+.3f}) {ms:6.3f} ms{note}", file=out)
    return log


def summary(log: dict) -> str:
    n = len(log["step"])
    if n == 0:
        return "no control steps ran (empty video or command file)"
    lat = np.asarray(log["latency_ms"])
    fails = sum(r is not None for r in log["fail_safe"])
    return f"{n} steps: SafetyFilter.step latency p50 {np.percentile(lat, 50):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms; fail-safes {fails}"


def _constant(a: float, omega: float, speed: float) -> Iterator[tuple[float, float, float]]:
    while True:
        yield a, omega, speed


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        providers = [p.strip() for p in args.providers.split(",")] if args.providers else None
        safety_filter = SafetyFilter(args.model, providers, threads=args.threads)
        period = safety_filter.spec.control_period_s
        if args.commands:
            commands = [(a, w, args.speed if v is None else v) for a, w, v in read_commands(args.commands)]
        else:
            commands = _constant(args.u_nom[0], args.u_nom[1], args.speed)
        frames = video_frames(args.video, period) if args.video is not None else camera_frames(args.camera, period)
        if not args.quiet:
            s = safety_filter.spec
            print(f"{args.model}: {s.image_width}x{s.image_height} px, stride {s.history_stride} x {s.control_period_s:g} s, trained={s.trained}, "
                  f"safe action (a={s.a_min:g}, omega=0)")
        log = stream(safety_filter, frames, commands, args.steps, quiet=args.quiet)
    except ValueError as err:
        print(f"student_edge.run: error: {err}", file=sys.stderr)
        return 2
    print(summary(log))
    if args.json:
        Path(args.json).write_text(json.dumps(log))
    return 0


if __name__ == "__main__":
    sys.exit(main())

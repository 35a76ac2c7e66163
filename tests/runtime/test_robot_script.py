"""The robot script (python -m student_edge.run) on a tiny video, and the robot side importing nothing heavy."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
from runtime_probe import SPEC, probe_expected

from student_edge import run as robot
from student_edge.runtime import SafetyFilter, downscale

ALLOWED = {"numpy", "onnxruntime", "cv2", "student_edge", "__main__", "_distutils_hack"}
"""Top-level modules the robot side may load besides the standard library (and setuptools' editable-install finder)."""


def write_video(path, n: int, fps: float, h: int = 2 * SPEC.image_height, w: int = 2 * SPEC.image_width, band: bool = False):
    """An MJPG video of n frames, frame k a flat grey of value 10 + (7 k mod 240) (so its mean identifies it); with
    ``band`` the rows outside the model's 2:1 centre band are white (a crop that keeps them changes the command)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    for k in range(n):
        img = np.full((h, w, 3), 10 + (7 * k) % 240, np.uint8)
        if band:
            y0 = (h - w // 2) // 2
            img[:y0], img[y0 + w // 2 :] = 255, 255
        writer.write(img)
    writer.release()
    return path


def decoded_rgb(path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            return out
        out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def test_video_at_the_control_rate_gives_one_step_per_frame(probe_file, tmp_path):
    video = write_video(tmp_path / "in.avi", n=12, fps=10.0)
    log_path = tmp_path / "log.json"
    assert robot.main(["--model", str(probe_file), "--video", str(video), "--u-nom", "0.4,-0.2", "--speed", "0.6", "--quiet", "--json", str(log_path)]) == 0
    log = json.loads(log_path.read_text())
    assert log["step"] == list(range(12)) and all(r is None for r in log["fail_safe"])
    np.testing.assert_allclose(log["stamp_s"], 0.1 * np.arange(12), atol=1e-9)
    # the same frames through SafetyFilter directly, and the closed form on the hand-built history
    frames = decoded_rgb(video)
    filt = SafetyFilter(probe_file)
    small = [cv2.resize(f, (SPEC.image_width, SPEC.image_height), interpolation=cv2.INTER_AREA) for f in frames]
    for k, f in enumerate(frames):
        u = filt.step(f, 0.6, (0.4, -0.2), stamp_s=0.1 * k)
        np.testing.assert_array_equal(log["u_safe"][k], u)
        d = SPEC.history_stride
        hist = np.stack([small[max(0, k - 2 * d)], small[max(0, k - d)], small[k]])
        np.testing.assert_allclose(u, probe_expected(hist, 0.6, (0.4, -0.2)), atol=1e-5)


def test_video_faster_than_the_control_rate_is_sampled_at_the_period(probe_file, tmp_path):
    video = write_video(tmp_path / "in30.avi", n=30, fps=30.0)
    log_path = tmp_path / "log.json"
    assert robot.main(["--model", str(probe_file), "--video", str(video), "--quiet", "--json", str(log_path)]) == 0
    log = json.loads(log_path.read_text())
    np.testing.assert_allclose(log["stamp_s"], 0.1 * np.arange(10), atol=1e-6)  # frames 0, 3, 6, ...


def test_slow_video_triggers_the_gap_fail_safe(probe_file, tmp_path):
    video = write_video(tmp_path / "in5.avi", n=4, fps=5.0)  # 0.2 s between frames > max_frame_gap_s 0.15
    log_path = tmp_path / "log.json"
    assert robot.main(["--model", str(probe_file), "--video", str(video), "--quiet", "--json", str(log_path)]) == 0
    log = json.loads(log_path.read_text())
    assert log["fail_safe"][0] is None and all("gap" in r for r in log["fail_safe"][1:])
    assert all(u == [SPEC.a_min, 0.0] for u in log["u_safe"][1:])


def test_commands_from_a_file(probe_file, tmp_path):
    video = write_video(tmp_path / "in.avi", n=8, fps=10.0)
    commands = tmp_path / "nominal.csv"
    rows = [(0.1 * k - 0.3, 0.2 - 0.05 * k, 0.1 * k) for k in range(5)]
    commands.write_text("a,omega,speed\n" + "".join(f"{a},{w},{v}\n" for a, w, v in rows))
    log_path = tmp_path / "log.json"
    assert robot.main(["--model", str(probe_file), "--video", str(video), "--commands", str(commands), "--quiet", "--json", str(log_path)]) == 0
    log = json.loads(log_path.read_text())
    assert len(log["step"]) == 5  # the stream stops with the shorter of video and commands
    np.testing.assert_allclose(log["u_nom"], [r[:2] for r in rows])
    filt = SafetyFilter(probe_file)
    for k, f in enumerate(decoded_rgb(video)[:5]):
        np.testing.assert_array_equal(log["u_safe"][k], filt.step(f, rows[k][2], rows[k][:2], stamp_s=0.1 * k))


def test_bad_inputs_exit_2_with_a_message(probe_file, tmp_path, capsys):
    assert robot.main(["--model", str(tmp_path / "absent.onnx"), "--video", "x.mp4"]) == 2
    assert "no filter file" in capsys.readouterr().err
    assert robot.main(["--model", str(probe_file), "--video", str(tmp_path / "absent.mp4")]) == 2
    assert "cannot open the video" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\n")
    video = write_video(tmp_path / "in.avi", n=2, fps=10.0)
    assert robot.main(["--model", str(probe_file), "--video", str(video), "--commands", str(bad)]) == 2
    assert "columns a and omega" in capsys.readouterr().err


def test_module_entry_point_prints_commands_and_latency(probe_file, tmp_path):
    video = write_video(tmp_path / "in.avi", n=6, fps=10.0)
    out = subprocess.run([sys.executable, "-m", "student_edge.run", "--model", str(probe_file), "--video", str(video)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert sum(line.startswith("step ") for line in lines) == 6
    assert "p50" in lines[-1] and "p99" in lines[-1] and lines[-1].startswith("6 steps")


def test_robot_side_imports_nothing_heavy():
    """The runtime and the robot script load only numpy, onnxruntime, OpenCV and the standard library."""
    code = (
        "import sys, json; import student_edge.runtime, student_edge.run;"
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules} - set(sys.stdlib_module_names))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    loaded = set(json.loads(out.stdout))
    extra = {m for m in loaded - ALLOWED if not m.startswith("__editable__")}
    assert not extra, f"the robot side imports {sorted(extra)}"
    assert {"numpy", "onnxruntime", "cv2"} <= loaded


@pytest.mark.parametrize("text", ["1", "a,b", "1,2,3"])
def test_u_nom_flag_needs_two_numbers(text):
    with pytest.raises(SystemExit):
        robot.build_parser().parse_args(["--model", "m", "--video", "v", "--u-nom", text])


@pytest.mark.parametrize("w, h", [(64, 48), (96, 54)])
def test_4_3_and_16_9_videos_run_with_no_flags(probe_file, tmp_path, w, h):
    """A 4:3 and a 16:9 video: every step decided by the model (no fail-safe), the crop printed once, and each command
    the model's on the centre band cropped by hand (the white rows above and below play no part)."""
    video = write_video(tmp_path / f"in{w}x{h}.avi", n=8, fps=10.0, h=h, w=w, band=True)
    log_path = tmp_path / "log.json"
    out = subprocess.run([sys.executable, "-m", "student_edge.run", "--model", str(probe_file), "--video", str(video), "--json", str(log_path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    crop_lines = [line for line in lines if line.startswith("camera frames")]
    assert len(crop_lines) == 1 and f"{w}x{h}" in crop_lines[0] and f"centre crop {w}x{w // 2}" in crop_lines[0], crop_lines
    assert sum(line.startswith("step ") for line in lines) == 8 and "fail-safes 0" in lines[-1]
    log = json.loads(log_path.read_text())
    y0 = (h - w // 2) // 2
    small = [downscale(f[y0 : y0 + w // 2], SPEC.image_width, SPEC.image_height) for f in decoded_rgb(video)]
    d = SPEC.history_stride
    for k in range(8):
        hist = np.stack([small[max(0, k - 2 * d)], small[max(0, k - d)], small[k]])
        np.testing.assert_allclose(log["u_safe"][k], probe_expected(hist, 0.5, (0.5, 0.0)), atol=1e-5)


def test_camera_hfov_flag(probe_file, tmp_path, capsys):
    """--camera-hfov: a wider camera runs (its crop printed), a narrower one is a start-up error naming the reason."""
    video = write_video(tmp_path / "in.avi", n=3, fps=10.0, h=80, w=160)
    assert robot.main(["--model", str(probe_file), "--video", str(video), "--camera-hfov", "130"]) == 0
    printed = capsys.readouterr().out
    assert "130 deg horizontal field of view (given)" in printed and "centre crop 107x53 at column 26, row 13" in printed
    assert robot.main(["--model", str(probe_file), "--video", str(video), "--camera-hfov", "90"]) == 2
    assert "narrower than the model's (110 deg)" in capsys.readouterr().err


def test_bad_commands_give_a_finite_command_every_step(probe_file, tmp_path):
    """NaN, negative and too-large speeds, a NaN command and a cell that is no number: every step prints a finite command
    (the braking one where the filter cannot decide), the run exits 0."""
    video = write_video(tmp_path / "in.avi", n=9, fps=10.0, h=48, w=64)
    commands = tmp_path / "bad.csv"
    rows = ["0.2,0.1,nan", "0.2,0.1,-0.05", "0.2,0.1,-3.0", "0.2,0.1,1.05", "0.2,0.1,25", "nan,0.1,0.5", "0.2,inf,0.5", "abc,0.1,0.5", "0.2,0.1,0.5"]
    commands.write_text("a,omega,speed\n" + "\n".join(rows) + "\n")
    log_path = tmp_path / "log.json"
    out = subprocess.run([sys.executable, "-m", "student_edge.run", "--model", str(probe_file), "--video", str(video), "--commands", str(commands), "--json", str(log_path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    steps = [line for line in out.stdout.splitlines() if line.startswith("step ")]
    assert len(steps) == 9
    for line in steps:
        a, omega = (float(x) for x in line.split("u_safe=(")[1].split(")")[0].split(","))
        assert np.isfinite(a) and np.isfinite(omega)
    log = json.loads(log_path.read_text())
    safe = [SPEC.a_min, 0.0]
    braked = [k for k, r in enumerate(log["fail_safe"]) if r is not None]
    assert braked == [0, 2, 4, 5, 6, 7] and all(log["u_safe"][k] == safe for k in braked)
    assert [k for k, w in enumerate(log["warning"]) if w] == [1, 3]  # -0.05 and 1.05 m/s clamped
    assert "fail-safes 6, clamped inputs 2" in out.stdout.splitlines()[-1]


def test_a_step_that_raises_still_commands(probe_file, tmp_path):
    """The loop's pattern: an exception in a step (here a patched step) gives the braking command, and the loop goes on."""
    filt = SafetyFilter(probe_file)
    real = filt.step

    def flaky(frame, speed, u_nom, stamp_s=None):
        if stamp_s == pytest.approx(0.2):
            raise RuntimeError("driver returned garbage")
        return real(frame, speed, u_nom, stamp_s=stamp_s)

    filt.step = flaky
    frames = [(0.1 * k, np.full((8, 16, 3), 10 * k, np.uint8)) for k in range(5)]
    log = robot.stream(filt, frames, robot._constant(0.1, 0.0, 0.3), None, quiet=True)
    assert log["step"] == [0, 1, 2, 3, 4]
    assert "RuntimeError: driver returned garbage" in log["fail_safe"][2] and log["u_safe"][2] == [SPEC.a_min, 0.0]
    assert "frame gap" in log["fail_safe"][3] and log["fail_safe"][4] is None  # the frame at 0.2 s never reached the filter


class FakeCapture:
    """A cv2.VideoCapture stand-in: frames with given POS_MSEC stamps (a variable frame rate file, or a driver's buffer times)."""

    def __init__(self, msecs, fps=30.0, fail_at=()):
        self.msecs, self.fps, self.fail_at, self.k = list(msecs), fps, set(fail_at), -1

    def isOpened(self):
        return True

    def _next(self):
        self.k += 1
        return self.k < len(self.msecs)

    def read(self):
        return (True, np.full((48, 64, 3), self.k + 1, np.uint8)) if self._next() else (False, None)

    def grab(self):
        if not self._next():
            raise cv2.error("camera unplugged")
        return self.k not in self.fail_at

    def retrieve(self):
        return True, np.full((48, 64, 3), self.k, np.uint8)

    def get(self, prop):
        return self.msecs[self.k] if prop == cv2.CAP_PROP_POS_MSEC and 0 <= self.k < len(self.msecs) else self.fps if prop == cv2.CAP_PROP_FPS else 0.0

    def release(self):
        pass


def test_video_stamps_are_the_files_frame_times(monkeypatch):
    """A variable-frame-rate file: the stamps are CAP_PROP_POS_MSEC, not index / fps, sampled one per period."""
    msecs = [0.0, 40.0, 95.0, 130.0, 210.0, 260.0, 300.0]
    monkeypatch.setattr(robot.cv2, "VideoCapture", lambda *a: FakeCapture(msecs))
    stamps = [t for t, _ in robot.video_frames("vfr.mp4", 0.1)]
    assert stamps == pytest.approx([0.0, 0.13, 0.21, 0.3])


def test_camera_stamps_come_from_the_driver(monkeypatch):
    """A camera whose driver stamps its buffers: those stamps are used (capture time, not read time); a failed grab
    gives a None frame (the filter brakes), not an exception."""
    msecs = [5000.0, 5100.0, 5200.0, 5300.0]
    monkeypatch.setattr(robot.cv2, "VideoCapture", lambda *a: FakeCapture(msecs, fail_at={2}))
    got = []
    for stamp, frame in robot.camera_frames(0, 0.001):
        got.append((stamp, frame is None))
        if len(got) == 4:
            break
    assert got == [(5.0, False), (5.1, False), (pytest.approx(time.monotonic(), abs=5.0), True), (5.3, False)]

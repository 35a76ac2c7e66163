"""The robot script (python -m student_edge.run) on a tiny video, and the robot side importing nothing heavy."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from runtime_probe import SPEC, probe_expected

from student_edge import run as robot
from student_edge.runtime import SafetyFilter

ALLOWED = {"numpy", "onnxruntime", "cv2", "student_edge", "__main__", "_distutils_hack"}
"""Top-level modules the robot side may load besides the standard library (and setuptools' editable-install finder)."""


def write_video(path, n: int, fps: float, h: int = 2 * SPEC.image_height, w: int = 2 * SPEC.image_width):
    """An MJPG video of n frames, frame k a flat grey of value 10 + (7 k mod 240) (so its mean identifies it)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    for k in range(n):
        writer.write(np.full((h, w, 3), 10 + (7 * k) % 240, np.uint8))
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

"""A recorded ROS bag through the filter (student_edge.replay, python -m student_edge.run --bag): bags written here with
rosbags, in every format, replay to exactly the commands of the same frames, speeds and commands fed to SafetyFilter.step."""

from __future__ import annotations

import csv
import math
import shutil
import warnings
from dataclasses import replace

import cv2
import numpy as np
import pytest
from bag_writer import CMD, IMAGE, ODOM, OTHER, Msg, decoded, recording, write_bag
from rosbags.highlevel import AnyReader
from runtime_probe import SPEC

from student_edge.replay import COLUMNS, INTERVENE_TOL, Topics, fail_safe_kind, replay_bag
from student_edge.run import main
from student_edge.runtime import SafetyFilter

T = SPEC.control_period_s
N = 16


def _frames(n: int = N, h: int = 32, w: int = 64) -> list[np.ndarray]:
    """Camera frames (2:1, larger than the model's view) whose means and patterns differ step to step."""
    rng = np.random.default_rng(3)
    out = []
    for k in range(n):
        f = np.full((h, w, 3), 20 + 13 * k, np.uint8)
        f[4:12, (3 * k) % (w - 8) : (3 * k) % (w - 8) + 8] = rng.integers(0, 256, 3)
        out.append(f)
    return out


SPEEDS = [0.0, 0.05, 0.12, 0.2, 0.28, 0.35, 0.4, 0.45, 0.5, 0.5, 0.48, 0.45, 0.4, 0.3, 0.2, 0.1]
# linear.x, angular.z: small changes of speed (inside the box), a jump from rest (clamped), turns
COMMANDS = [(0.5, 0.0)] + [(v + 0.05 * math.sin(k), 0.4 * math.cos(k)) for k, v in enumerate(SPEEDS[1:], 1)]


def _direct(path, frames, speeds, commands, stamps) -> list[tuple[np.ndarray, str | None]]:
    """(u_safe, fail-safe reason) of each step fed to SafetyFilter.step by hand: u_nom = ((linear.x - v) / T, angular.z)."""
    filt = SafetyFilter(path)
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for rgb, v, (lx, az), t in zip(frames, speeds, commands, stamps):
            out.append((filt.step(rgb, v, ((lx - v) / T, az), stamp_s=t), filt.last_fail_safe))
    return out


def _u_safe(result) -> np.ndarray:
    return np.array([[r["u_safe_a"], r["u_safe_omega"]] for r in result.rows])


def _read_back(path) -> dict[str, list]:
    """Topic -> [(receive ns, message)] of a bag (a .bag file or a ROS 2 folder)."""
    out: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


FORMATS = [  # (bag format, compressed image, TwistStamped command)
    ("ros1", None, False),
    ("ros1", "jpeg", True),
    ("sqlite3", None, True),
    ("mcap", None, False),
    ("mcap", "png", True),
]


@pytest.mark.parametrize("fmt, compressed, stamped", FORMATS)
def test_replay_equals_the_same_inputs_fed_to_step(probe_file, tmp_path, fmt, compressed, stamped):
    frames = _frames()
    bag = write_bag(tmp_path / ("run.bag" if fmt == "ros1" else "run"), fmt, recording(frames, SPEEDS, COMMANDS), compressed=compressed, stamped_cmd=stamped)
    topics = Topics(image=IMAGE + ("/compressed" if compressed else ""))
    result = replay_bag(probe_file, bag, tmp_path / "out", topics=topics)
    stamps = [100.0 + k * T for k in range(N)]
    expected = _direct(probe_file, [decoded(f, compressed) for f in frames], SPEEDS, COMMANDS, stamps)
    assert len(result.rows) == N
    np.testing.assert_array_equal(_u_safe(result), np.array([u for u, _ in expected]))
    assert [r["fail_safe"] for r in result.rows] == [reason for _, reason in expected]
    for k, r in enumerate(result.rows):
        v, (lx, az) = SPEEDS[k], COMMANDS[k]
        assert (r["v_mps"], r["cmd_linear_x"], r["cmd_angular_z"]) == (v, lx, az)
        assert (r["u_nom_a"], r["u_nom_omega"]) == ((lx - v) / T, az)
        assert r["safe_linear_x"] == v + r["u_safe_a"] * T and r["safe_angular_z"] == r["u_safe_omega"]
        assert r["image_stamp_s"] == pytest.approx(stamps[k], abs=1e-9)
        # a plain Twist has no header: its stamp is the time the bag received it
        assert r["stamp_s"] == pytest.approx(stamps[k] + (0.0 if stamped else 0.006), abs=1e-9)
        assert r["intervened"] == bool(np.abs(_u_safe(result)[k] - [r["u_nom_a"], r["u_nom_omega"]]).max() > INTERVENE_TOL)
    assert result.rows[0]["clamped"] and "clamped" in result.rows[0]["warning"]  # 0.5 m/s from rest: 5 m/s^2
    assert result.rows[0]["u_safe_a"] <= SPEC.a_max
    assert all(math.isfinite(r["latency_ms"]) and r["latency_ms"] > 0 for r in result.rows)


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_the_output_bag_reads_back_with_every_input_message_and_the_filtered_command(probe_file, tmp_path, fmt):
    frames = _frames()
    bag = write_bag(tmp_path / ("run.bag" if fmt == "ros1" else "run"), fmt, recording(frames, SPEEDS, COMMANDS), stamped_cmd=fmt == "mcap")
    result = replay_bag(probe_file, bag, tmp_path / "out")
    assert result.bag == tmp_path / "out" / ("run_safe.bag" if fmt == "ros1" else "run_safe")
    if fmt != "ros1":
        storage = "mcap" if fmt == "mcap" else "sqlite3"
        assert f"storage_identifier: {storage}" in (result.bag / "metadata.yaml").read_text()
    original, copy = _read_back(bag), _read_back(result.bag)
    assert set(copy) == set(original) | {CMD + "_safe"}
    for topic, messages in original.items():
        assert [t for t, _ in copy[topic]] == [t for t, _ in messages]
    np.testing.assert_array_equal(copy[IMAGE][3][1].data, original[IMAGE][3][1].data)
    assert [m.data for _, m in copy[OTHER]] == [m.data for _, m in original[OTHER]]
    safe = copy[CMD + "_safe"]
    assert [t for t, _ in safe] == [t for t, _ in original[CMD]]  # at the input command's receive time: plays beside it
    for (_, msg), row, (_, nominal) in zip(safe, result.rows, original[CMD]):
        twist = msg.twist if fmt == "mcap" else msg
        assert (twist.linear.x, twist.angular.z) == (row["safe_linear_x"], row["safe_angular_z"])
        if fmt == "mcap":
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (nominal.header.stamp.sec, nominal.header.stamp.nanosec)
    with pytest.raises(ValueError, match="exists already"):
        replay_bag(probe_file, bag, tmp_path / "out")


def test_a_single_mcap_or_db3_file_opens_with_or_without_its_folder(probe_file, tmp_path):
    frames = _frames()
    folder = write_bag(tmp_path / "run", "mcap", recording(frames, SPEEDS, COMMANDS))
    reference = _u_safe(replay_bag(probe_file, folder, tmp_path / "a"))
    (file,) = folder.glob("*.mcap")
    np.testing.assert_array_equal(_u_safe(replay_bag(probe_file, file, tmp_path / "b")), reference)  # the folder's metadata.yaml lists it
    bare = tmp_path / "bare" / "recorded.mcap"
    bare.parent.mkdir()
    shutil.copy(file, bare)  # no metadata.yaml beside it: its own topic table
    result = replay_bag(probe_file, bare, tmp_path / "c")
    np.testing.assert_array_equal(_u_safe(result), reference)
    assert result.bag == tmp_path / "c" / "recorded_safe" and (result.bag / "metadata.yaml").is_file()
    db3_folder = write_bag(tmp_path / "run_db3", "sqlite3", recording(frames, SPEEDS, COMMANDS))
    (db3,) = db3_folder.glob("*.db3")
    np.testing.assert_array_equal(_u_safe(replay_bag(probe_file, db3, tmp_path / "d")), reference)
    bare_db3 = tmp_path / "bare" / "recorded.db3"
    shutil.copy(db3, bare_db3)
    np.testing.assert_array_equal(_u_safe(replay_bag(probe_file, bare_db3, tmp_path / "e")), reference)


def test_a_missing_topic_names_the_bags_topics(probe_file, tmp_path):
    bag = write_bag(tmp_path / "run.bag", "ros1", recording(_frames(4), SPEEDS[:4], COMMANDS[:4]), compressed="png")
    with pytest.raises(ValueError) as err:
        replay_bag(probe_file, bag, tmp_path / "out")  # the default image topic is the raw one
    text = str(err.value)
    assert "no topic '/camera/image_raw' for --image-topic" in text
    assert "/camera/image_raw/compressed (sensor_msgs/msg/CompressedImage)" in text and "/odom (nav_msgs/msg/Odometry)" in text
    assert "topics of that type: /camera/image_raw/compressed" in text
    with pytest.raises(ValueError, match="topic '/odom' for --cmd-topic is nav_msgs/msg/Odometry, expected geometry_msgs"):
        replay_bag(probe_file, bag, tmp_path / "out", topics=Topics(image=IMAGE + "/compressed", cmd=ODOM))
    assert not (tmp_path / "out").exists()  # nothing written before the topics are checked


def test_cli_missing_topic_exits_2_naming_the_topics(probe_file, tmp_path, capsys):
    bag = write_bag(tmp_path / "run", "mcap", recording(_frames(4), SPEEDS[:4], COMMANDS[:4]))
    assert main(["--model", str(probe_file), "--bag", str(bag), "--out", str(tmp_path / "out"), "--odom-topic", "/wheel_odom"]) == 2
    err = capsys.readouterr().err
    assert "no topic '/wheel_odom' for --odom-topic" in err and "/odom (nav_msgs/msg/Odometry)" in err and "/cmd_vel (geometry_msgs/msg/Twist)" in err


def test_cli_writes_every_output_and_the_summary(probe_file, tmp_path, capsys):
    frames = _frames()
    bag = write_bag(tmp_path / "run", "mcap", recording(frames, SPEEDS, COMMANDS))
    out = tmp_path / "out"
    assert main(["--model", str(probe_file), "--bag", str(bag), "--out", str(out), "--video"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    summary = lines[-1]
    assert summary.startswith(f"{N} steps: ") and "interventions" in summary and "1 with u_nom clamped" in summary
    assert "fail-safes" in summary and "p50" in summary and "p95" in summary
    assert any(line == f"wrote {out / 'commands.mp4'}" for line in lines)
    with open(out / "commands.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS and len(rows) == N
    assert {"u_safe_a", "u_safe_omega", "u_nom_a", "u_nom_omega", "stamp_s", "v_mps", "fail_safe"} <= set(rows[0])
    direct = _direct(probe_file, frames, SPEEDS, COMMANDS, [100.0 + k * T for k in range(N)])
    np.testing.assert_array_equal([[float(r["u_safe_a"]), float(r["u_safe_omega"])] for r in rows], [u for u, _ in direct])  # repr: exact
    png = cv2.imread(str(out / "commands.png"))
    assert png is not None and png.shape[0] > 400
    cap = cv2.VideoCapture(str(out / "commands.mp4"))
    count = 0
    while cap.read()[0]:
        count += 1
    assert count == N and cap.get(cv2.CAP_PROP_FRAME_WIDTH) >= 480
    with pytest.raises(SystemExit):
        main(["--model", str(probe_file), "--bag", str(bag)])  # --out is required with --bag
    with pytest.raises(SystemExit):
        main(["--model", str(probe_file), "--bag", str(bag), "--video", "in.mp4", "--out", str(out)])  # two sources


def test_out_of_order_and_duplicated_messages(probe_file, tmp_path):
    """Images received out of order (each before the command that needs it) and duplicated images change nothing; a
    duplicated command is one more step, on the same frame (the runtime's repeated-stamp rule)."""
    frames = _frames()
    base = recording(frames, SPEEDS, COMMANDS)
    reference = _u_safe(replay_bag(probe_file, write_bag(tmp_path / "a", "mcap", base, stamped_cmd=True), tmp_path / "out_a"))
    shuffled = []
    for m in base:  # image k+1 is received before image k, and commands come after both
        if m.kind == "image":
            k = round((m.stamp_s - 100.0) / T)
            m = replace(m, received_s=100.0 + (k + (0 if k % 2 else 1)) * T + (0.0005 if k % 2 else 0.0001))
        elif m.kind == "cmd":
            m = replace(m, received_s=m.received_s + T)
        shuffled.append(m)
    assert sorted(shuffled, key=lambda m: m.received_s) != sorted(base, key=lambda m: m.received_s)
    doubled = base + [replace(m, received_s=m.received_s + 0.0001) for m in base if m.kind == "image"]
    for name, messages in (("shuffled", shuffled), ("doubled", doubled)):
        got = replay_bag(probe_file, write_bag(tmp_path / name, "mcap", messages, stamped_cmd=True), tmp_path / f"out_{name}")
        np.testing.assert_array_equal(_u_safe(got), reference, err_msg=name)
    repeat = base + [replace(m, received_s=m.received_s + 0.001) for m in base if m.kind == "cmd" and round((m.stamp_s - 100.0) / T) == 6]
    got = replay_bag(probe_file, write_bag(tmp_path / "repeat", "mcap", repeat, stamped_cmd=True), tmp_path / "out_repeat")
    order = list(range(7)) + [6] + list(range(7, N))
    expected = _direct(probe_file, [frames[k] for k in order], [SPEEDS[k] for k in order], [COMMANDS[k] for k in order], [100.0 + k * T for k in order])
    assert len(got.rows) == N + 1
    np.testing.assert_array_equal(_u_safe(got), np.array([u for u, _ in expected]))
    assert got.rows[7]["image_stamp_s"] == got.rows[6]["image_stamp_s"] and got.rows[7]["fail_safe"] is None  # one repeat is allowed


def test_a_dropped_frame_is_the_runtimes_frame_gap(probe_file, tmp_path):
    frames = _frames()
    messages = [m for m in recording(frames, SPEEDS, COMMANDS) if not (m.kind == "image" and round((m.stamp_s - 100.0) / T) == 5)]
    result = replay_bag(probe_file, write_bag(tmp_path / "run.bag", "ros1", messages), tmp_path / "out")
    reasons = [r["fail_safe"] for r in result.rows]
    assert reasons[5] is None and result.rows[5]["image_stamp_s"] == pytest.approx(100.0 + 4 * T)  # step 5 repeats frame 4 (allowed once)
    assert reasons[6].startswith("frame gap 0.200 s") and fail_safe_kind(reasons[6]) == "frame gap"
    assert all(r is None for k, r in enumerate(reasons) if k != 6)
    order = [0, 1, 2, 3, 4, 4] + list(range(6, N))
    expected = _direct(probe_file, [frames[k] for k in order], SPEEDS, COMMANDS, [100.0 + k * T for k in order])
    np.testing.assert_array_equal(_u_safe(result), np.array([u for u, _ in expected]))
    assert "frame gap: 1" in result.summary and "1 fail-safes" in result.summary


def test_commands_before_the_first_image_or_odometry_brake_with_that_reason(probe_file, tmp_path):
    frames = _frames(6)
    messages = recording(frames, SPEEDS[:6], COMMANDS[:6])
    messages = [m for m in messages if not (m.kind == "image" and m.stamp_s < 100.0 + 1.5 * T) and not (m.kind == "odom" and m.stamp_s < 100.0 + 2.5 * T)]
    result = replay_bag(probe_file, write_bag(tmp_path / "run", "sqlite3", messages), tmp_path / "out")
    reasons = [r["fail_safe"] for r in result.rows]
    assert reasons[0].startswith("no image at or before") and reasons[1].startswith("no image at or before")
    assert reasons[2].startswith("no odometry at or before") and reasons[3] is None
    assert result.rows[0]["safe_linear_x"] == 0.0 and math.isnan(result.rows[0]["latency_ms"])
    np.testing.assert_array_equal(_u_safe(result)[:3], [[SPEC.a_min, 0.0]] * 3)


def test_a_unit_error_in_the_command_topic_brakes(probe_file, tmp_path):
    """A command in mm/s: linear.x 500 'm/s' from 0.3 m/s is ~5000 m/s^2, beyond the factor: the runtime brakes, naming it."""
    frames = _frames(4)
    messages = recording(frames, [0.3] * 4, [(0.3, 0.0), (500.0, 0.0), (0.35, 0.1), (0.3, 0.0)])
    result = replay_bag(probe_file, write_bag(tmp_path / "run.bag", "ros1", messages), tmp_path / "out")
    assert "unit error" in result.rows[1]["fail_safe"] and result.rows[1]["u_safe_a"] == SPEC.a_min
    assert result.rows[1]["safe_linear_x"] == pytest.approx(0.3 + SPEC.a_min * T)
    assert [r["fail_safe"] for k, r in enumerate(result.rows) if k != 1] == [None, None, None]


@pytest.mark.parametrize("compressed", [None, "png", "jpeg"])
def test_images_convert_to_rgb_in_channel_order(compressed):
    """bgr8 Image and PNG / JPEG CompressedImage come back as RGB (the probe filter sees only means: it cannot tell the channels apart)."""
    from bag_writer import encode_image
    from rosbags.typesys import Stores, get_typestore

    from student_edge.bag import image_rgb

    rgb = np.zeros((6, 10, 3), np.uint8)
    rgb[..., 0], rgb[:3, :, 1] = 200, 90  # red everywhere, green in the top half
    got = image_rgb(encode_image(get_typestore(Stores.ROS2_HUMBLE), rgb, 0.0, compressed))
    assert got.dtype == np.uint8 and got.shape == rgb.shape
    np.testing.assert_array_equal(got, decoded(rgb, compressed))
    assert got[..., 0].mean() > 150 and got[..., 2].mean() < 30


def test_an_image_that_cannot_be_converted_brakes_with_the_reason(probe_file, tmp_path):
    from rosbags.typesys import Stores, get_typestore

    from student_edge.bag import image_rgb

    store = get_typestore(Stores.ROS2_HUMBLE)
    bad = store.types["sensor_msgs/msg/CompressedImage"](header=store.types["std_msgs/msg/Header"](stamp=store.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""),
                                                         format="jpeg", data=np.frombuffer(b"not a jpeg", np.uint8))
    with pytest.raises(ValueError, match="cannot convert the image"):
        image_rgb(bad)

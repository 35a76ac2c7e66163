"""student_edge.runtime.SafetyFilter against the closed-form probe filter: history, resizing, clipping, errors, fail-safes."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import onnxruntime as ort
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from onnx import TensorProto
from runtime_probe import SPEC, probe_expected, probe_model

from student_edge.runtime import METADATA_KEYS, FailSafeWarning, FilterSpec, InputWarning, SafetyFilter

H, Wd, D = SPEC.image_height, SPEC.image_width, SPEC.history_stride
SAFE = np.array([SPEC.a_min, 0.0])


def frame(value: int, h: int = H, w: int = Wd) -> np.ndarray:
    """A frame whose mean identifies it: constant ``value`` with a small pattern."""
    f = np.full((h, w, 3), value, np.uint8)
    f[0, 0] = (value * 7) % 256
    return f


def run(filt: SafetyFilter, frames, speed=0.3, u_nom=(0.2, -0.1), t0=0.0):
    return [filt.step(f, speed, u_nom, stamp_s=t0 + k * SPEC.control_period_s) for k, f in enumerate(frames)]


def test_metadata_round_trip_and_strings():
    props = SPEC.to_metadata()
    assert set(props) == set(METADATA_KEYS)
    assert props["trained"] == "false" and replace(SPEC, trained=True).to_metadata()["trained"] == "true"
    assert all(isinstance(v, str) for v in props.values())
    assert FilterSpec.from_metadata(props) == SPEC
    odd = replace(SPEC, control_period_s=0.1 + 1e-15, fov_deg=1 / 3)
    assert FilterSpec.from_metadata(odd.to_metadata()) == odd  # floats round-trip exactly


def test_metadata_errors_name_the_key():
    props = SPEC.to_metadata()
    with pytest.raises(ValueError, match="history_stride"):
        FilterSpec.from_metadata({k: v for k, v in props.items() if k != "history_stride"})
    with pytest.raises(ValueError, match="trained"):
        FilterSpec.from_metadata({**props, "trained": "yes"})
    with pytest.raises(ValueError, match="a_min"):
        FilterSpec.from_metadata({**props, "a_min": "nan"})
    with pytest.raises(ValueError, match="schema_version"):
        FilterSpec.from_metadata({**props, "schema_version": "99"})
    with pytest.raises(ValueError, match="v_max"):
        FilterSpec.from_metadata({**props, "v_max": "-1.0"})
    with pytest.raises(ValueError, match="stamp_tolerance_s"):
        FilterSpec.from_metadata({**props, "stamp_tolerance_s": "0.1"})  # a whole period: two frames could match one target


def test_history_and_outputs_match_the_model_on_hand_built_histories(probe_file):
    """Each step equals the closed form and a direct InferenceSession call on [t-2D, t-D, t], the oldest frame repeating at first."""
    filt = SafetyFilter(probe_file)
    session = ort.InferenceSession(str(probe_file), providers=["CPUExecutionProvider"])
    frames = [frame(10 + 20 * k) for k in range(9)]
    speeds = np.linspace(0.0, 0.8, 9)
    for k, f in enumerate(frames):
        u_nom = (0.1 * k - 0.4, 0.05 * k)
        u = filt.step(f, speeds[k], u_nom, stamp_s=0.1 * k)
        hist = np.stack([frames[max(0, k - 2 * D)], frames[max(0, k - D)], frames[k]])
        np.testing.assert_array_equal(filt.history(), hist)
        direct = session.run(None, {"frames": hist[None], "speed": np.float32([[speeds[k]]]), "u_nom": np.float32([u_nom])})[0][0]
        np.testing.assert_allclose(u, direct, atol=0, rtol=0)
        np.testing.assert_allclose(u, probe_expected(hist, speeds[k], u_nom), atol=1e-5)
        assert filt.last_fail_safe is None
        assert filt.history_full == (k >= 2 * D)


def test_history_keeps_copies_of_reused_camera_buffers(probe_file):
    filt = SafetyFilter(probe_file)
    buffer = frame(10)
    filt.step(buffer, 0.3, (0.1, 0.0), stamp_s=0.0)
    buffer[:] = frame(90)  # a driver that fills the same array each frame
    filt.step(buffer, 0.3, (0.1, 0.0), stamp_s=0.1)
    np.testing.assert_array_equal(filt.history(), np.stack([frame(10), frame(10), frame(90)]))


def test_reset_restarts_the_history(probe_file):
    filt = SafetyFilter(probe_file)
    run(filt, [frame(10 * k) for k in range(6)])
    filt.reset()
    u = filt.step(frame(200), 0.3, (0.2, -0.1), stamp_s=100.0)
    np.testing.assert_array_equal(filt.history(), np.stack([frame(200)] * 3))
    np.testing.assert_allclose(u, probe_expected(np.stack([frame(200)] * 3), 0.3, (0.2, -0.1)), atol=1e-5)


def test_frames_are_resized_to_the_model_size(probe_file):
    """A frame at twice the size, each pixel a 2x2 block, area-resizes exactly to the model-size frame."""
    rng = np.random.default_rng(0)
    small = rng.integers(0, 256, (H, Wd, 3), dtype=np.uint8)
    big = np.repeat(np.repeat(small, 2, axis=0), 2, axis=1)
    a, b = SafetyFilter(probe_file), SafetyFilter(probe_file)
    ua, ub = a.step(big, 0.5, (0.0, 0.0), stamp_s=0.0), b.step(small, 0.5, (0.0, 0.0), stamp_s=0.0)
    np.testing.assert_array_equal(a.history(), b.history())
    np.testing.assert_array_equal(ua, ub)


@pytest.mark.parametrize("graph_clips", [True, False])
@pytest.mark.parametrize("push, expected", [((8.0, 8.0), (SPEC.a_max, SPEC.omega_max)), ((-8.0, -8.0), (SPEC.a_min, -SPEC.omega_max)), ((8.0, -8.0), (SPEC.a_max, -SPEC.omega_max))])
def test_output_is_clipped_to_the_action_box(write_probe, graph_clips, push, expected):
    """The runtime clips by itself: a graph without its own clip (graph_clips=False) still gives commands in the box.
    The frame at t pushes the model's output out of the box (a u_nom outside the box would be clamped before the model)."""
    filt = SafetyFilter(write_probe("clip.onnx", clip=graph_clips, weights=np.array([[0.0, 0.0], [0.0, 0.0], push], np.float32)))
    np.testing.assert_array_equal(filt.step(frame(255), 0.2, (0.1, 0.2), stamp_s=0.0), expected)
    assert filt.last_warning is None
    filt = SafetyFilter(write_probe("inside.onnx", clip=graph_clips))
    inside = filt.step(frame(100), 0.2, (0.1, 0.2), stamp_s=0.0)
    np.testing.assert_allclose(inside, probe_expected(np.stack([frame(100)] * 3), 0.2, (0.1, 0.2)), atol=1e-5)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((H, Wd), np.uint8), r"\(rows, columns, 3\)"),
        (np.zeros((H, Wd, 4), np.uint8), r"\(rows, columns, 3\)"),
        (np.zeros((1, H, Wd, 3), np.uint8), r"\(rows, columns, 3\)"),
        (np.zeros((H, Wd, 3), np.float32), "uint8"),
        (np.zeros((H, Wd, 3), np.uint16), "uint8"),
        (np.zeros((0, Wd, 3), np.uint8), "uint8"),
        ([[[0, 0, 0]]], "list"),
        ("frame.png", "str"),
    ],
)
def test_malformed_frames_brake_and_restart_the_history(probe_file, bad, match):
    """A frame a driver got wrong is a fail-safe with the reason, never an exception; the history restarts."""
    filt = SafetyFilter(probe_file)
    run(filt, [frame(10), frame(20)])
    with pytest.warns(FailSafeWarning, match=match):
        u = filt.step(bad, 0.3, (0.0, 0.0), stamp_s=0.2)
    np.testing.assert_array_equal(u, SAFE)
    assert filt.last_fail_safe.startswith("camera frame must be a uint8 RGB array (rows, columns, 3)")
    u = filt.step(frame(90), 0.3, (0.0, 0.0), stamp_s=0.3)
    assert filt.last_fail_safe is None
    np.testing.assert_array_equal(filt.history(), np.stack([frame(90)] * 3))


@pytest.mark.parametrize(
    "speed, u_nom, match",
    [(0.3, (0.0, 0.0, 0.0), "u_nom must be two numbers"), ([0.3, 0.4], (0.0, 0.0), "speed must be one number"), ("fast", (0.0, 0.0), "speed must be one number"),
     (0.3, "ab", "u_nom must be two numbers"), (0.3, None, "u_nom must be two numbers")],
)
def test_malformed_commands_brake(probe_file, speed, u_nom, match):
    filt = SafetyFilter(probe_file)
    with pytest.warns(FailSafeWarning, match=match):
        u = filt.step(frame(1), speed, u_nom, stamp_s=0.0)
    np.testing.assert_array_equal(u, SAFE)
    assert match in filt.last_fail_safe


def test_errors_inside_the_step_brake(probe_file):
    """An exception from onnxruntime (or from the runtime itself) gives the fail-safe command, and the loop goes on."""
    filt = SafetyFilter(probe_file)
    session = filt.session

    class Broken:
        def run(self, *args):
            raise RuntimeError("CUDA error: device lost")

    filt.session = Broken()
    with pytest.warns(FailSafeWarning, match="error in the filter step.*device lost"):
        u = filt.step(frame(1), 0.3, (0.1, 0.0), stamp_s=0.0)
    np.testing.assert_array_equal(u, SAFE)
    filt.session = session
    u = filt.step(frame(2), 0.3, (0.1, 0.0), stamp_s=0.1)
    assert filt.last_fail_safe is None and np.isfinite(u).all()


def test_brake_is_the_files_braking_command(probe_file):
    """``brake`` (for a robot loop's own errors) returns (a_min, 0) of the file and records the reason."""
    filt = SafetyFilter(probe_file)
    with pytest.warns(FailSafeWarning, match="odometry timeout"):
        u = filt.brake("odometry timeout")
    np.testing.assert_array_equal(u, [SPEC.a_min, 0.0])
    assert filt.last_fail_safe == "odometry timeout"
    u[0] = 5.0  # a copy: the caller cannot change the safe action
    np.testing.assert_array_equal(filt.safe_action, SAFE)


@pytest.mark.parametrize(
    "speed, u_nom",
    [(float("nan"), (0.1, 0.0)), (float("inf"), (0.1, 0.0)), (0.3, (float("nan"), 0.0)), (0.3, (0.1, -float("inf")))],
)
def test_non_finite_inputs_give_the_safe_action(probe_file, speed, u_nom):
    filt = SafetyFilter(probe_file)
    run(filt, [frame(10), frame(20)])
    with pytest.warns(FailSafeWarning, match="non-finite"):
        u = filt.step(frame(30), speed, u_nom, stamp_s=0.2)
    np.testing.assert_array_equal(u, SAFE)
    assert "non-finite" in filt.last_fail_safe
    # the frame itself was fine: the history keeps it and the next step is normal
    u = filt.step(frame(40), 0.3, (0.1, 0.0), stamp_s=0.3)
    hist = np.stack([frame(10), frame(20), frame(40)])
    np.testing.assert_allclose(u, probe_expected(hist, 0.3, (0.1, 0.0)), atol=1e-5)
    assert filt.last_fail_safe is None


def test_missing_frame_brakes_and_restarts_the_history(probe_file):
    filt = SafetyFilter(probe_file)
    run(filt, [frame(10 * k) for k in range(5)])
    with pytest.warns(FailSafeWarning, match="no camera frame"):
        u = filt.step(None, 0.3, (0.1, 0.0), stamp_s=0.5)
    np.testing.assert_array_equal(u, SAFE)
    u = filt.step(frame(250), 0.3, (0.1, 0.0), stamp_s=0.6)
    np.testing.assert_array_equal(filt.history(), np.stack([frame(250)] * 3))
    np.testing.assert_allclose(u, probe_expected(np.stack([frame(250)] * 3), 0.3, (0.1, 0.0)), atol=1e-5)


@pytest.mark.parametrize("gap", [SPEC.max_frame_gap_s + 1e-3, 1.0, -0.1, float("nan")])
def test_frame_gap_brakes_and_restarts_the_history(probe_file, gap):
    filt = SafetyFilter(probe_file)
    run(filt, [frame(10 * k) for k in range(5)])
    with pytest.warns(FailSafeWarning, match="frame (gap|stamp)"):
        u = filt.step(frame(200), 0.3, (0.1, 0.0), stamp_s=0.4 + gap)
    np.testing.assert_array_equal(u, SAFE)
    restart = 0.4 + gap if np.isfinite(gap) else 5.0
    u = filt.step(frame(210), 0.3, (0.1, 0.0), stamp_s=restart + 0.1)
    assert filt.last_fail_safe is None
    expected_hist = np.stack([frame(200), frame(200), frame(210)]) if np.isfinite(gap) else np.stack([frame(210)] * 3)
    np.testing.assert_array_equal(filt.history(), expected_hist)
    np.testing.assert_allclose(u, probe_expected(expected_hist, 0.3, (0.1, 0.0)), atol=1e-5)


def test_gap_within_the_allowance_is_accepted(probe_file):
    filt = SafetyFilter(probe_file)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FailSafeWarning)
        filt.step(frame(1), 0.3, (0.1, 0.0), stamp_s=0.0)
        filt.step(frame(2), 0.3, (0.1, 0.0), stamp_s=SPEC.max_frame_gap_s)
    assert filt.last_fail_safe is None


def test_non_finite_model_output_gives_the_safe_action(write_probe):
    path = write_probe("nan.onnx", weights=np.full((3, 2), np.nan, np.float32))
    filt = SafetyFilter(path)
    with pytest.warns(FailSafeWarning, match="not finite"):
        u = filt.step(frame(1), 0.3, (0.1, 0.0), stamp_s=0.0)
    np.testing.assert_array_equal(u, SAFE)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["ok", "none", "nan_speed", "inf_u", "gap", "big", "4:3", "grey", "float", "neg_speed", "fast", "nan_u", "repeat"]),
            st.integers(0, 255),
            st.floats(-5, 5, allow_nan=False),
            st.floats(-5, 5, allow_nan=False),
        ),
        min_size=1,
        max_size=12,
    )
)
def test_any_input_sequence_gives_a_finite_command_in_the_box(steps):
    """Property: whatever arrives (frames, missing frames, NaN, gaps, other sizes), the command is finite and inside the box."""
    import tempfile
    from pathlib import Path

    import onnx

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "probe.onnx"
        onnx.save(probe_model(), str(path))
        filt = SafetyFilter(path)
        t, stamped = 0.0, False
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FailSafeWarning)
            warnings.simplefilter("ignore", InputWarning)  # commands up to 5 are clamped into the training range
            for kind, value, a, w in steps:
                if kind != "repeat":
                    t += 1.0 if kind == "gap" else SPEC.control_period_s
                size = {"big": (2 * H, 2 * Wd), "4:3": (3 * Wd // 4, Wd)}.get(kind, (H, Wd))
                f = {"none": None, "grey": np.zeros((H, Wd), np.uint8), "float": np.zeros((H, Wd, 3))}.get(kind, frame(value, *size))
                speed = {"nan_speed": float("nan"), "neg_speed": -3.0, "fast": 40.0}.get(kind, 0.4)
                u_nom = {"inf_u": (a, float("inf")), "nan_u": (float("nan"), w)}.get(kind, (a, w))
                u = filt.step(f, speed, u_nom, stamp_s=t)
                assert u.shape == (2,) and np.isfinite(u).all()
                assert SPEC.a_min <= u[0] <= SPEC.a_max and abs(u[1]) <= SPEC.omega_max
                if kind in ("none", "grey", "float", "nan_speed", "neg_speed", "fast", "inf_u", "nan_u") or (kind == "gap" and stamped):
                    np.testing.assert_array_equal(u, SAFE)
                    assert filt.last_fail_safe
                # a missing or malformed frame, or a stale camera, restarts the history (and the gap clock with it)
                stamped = kind not in ("none", "grey", "float") and not (filt.last_fail_safe or "").startswith("stale")


def test_default_stamps_use_the_monotonic_clock(probe_file):
    filt = SafetyFilter(probe_file)
    filt.step(frame(1), 0.3, (0.1, 0.0))
    filt.step(frame(2), 0.3, (0.1, 0.0))
    assert filt.last_fail_safe is None


def test_files_that_are_not_filters_are_refused(write_probe, tmp_path):
    with pytest.raises(ValueError, match="uint8"):
        SafetyFilter(write_probe("float_frames.onnx", frames_type=TensorProto.FLOAT))
    for key in ("max_frame_gap_s", "v_max", "head", "stamp_tolerance_s", "max_stale_s"):
        props = {k: v for k, v in SPEC.to_metadata().items() if k != key}
        with pytest.raises(ValueError, match=key):
            SafetyFilter(write_probe(f"no_{key}.onnx", metadata=props))
    with pytest.raises(ValueError, match="schema_version 1.*re-export"):
        SafetyFilter(write_probe("old.onnx", metadata={**SPEC.to_metadata(), "schema_version": "1"}))
    with pytest.raises(ValueError, match="image size"):
        SafetyFilter(write_probe("other_size.onnx", metadata=replace(SPEC, image_width=2 * Wd).to_metadata()))
    with pytest.raises(ValueError, match="no filter file"):
        SafetyFilter(tmp_path / "absent.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="onnxruntime cannot load"):
        SafetyFilter(tmp_path / "junk.onnx")


def test_unavailable_provider_is_an_error(probe_file):
    missing = [p for p in ("TensorrtExecutionProvider", "CUDAExecutionProvider") if p not in ort.get_available_providers()]
    if not missing:
        pytest.skip("this onnxruntime build has both GPU providers")
    with pytest.raises(ValueError, match="not available"):
        SafetyFilter(probe_file, providers=[missing[0], "CPUExecutionProvider"])

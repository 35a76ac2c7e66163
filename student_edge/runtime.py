"""The robot-side safety filter: one exported ONNX file run with onnxruntime, nothing else.

This module imports only numpy, onnxruntime, OpenCV and the standard library, so it
runs on a robot (a Jetson, a laptop) that has neither the simulator nor PyTorch
(`pip install dcbf` without extras). A test checks ``sys.modules``.

The file describes itself (``FilterSpec``, stored as ONNX ``metadata_props``): image
size, history stride D, control period, action box, camera field of view, the
training data's config hash, versions, and whether the weights were trained. The
graph has inputs ``frames`` uint8 [B, 3, H, W, 3] (RGB at t-2D, t-D, t, oldest
first, rows x columns x channels as a camera gives them), ``speed`` float32 [B, 1]
(m/s) and ``u_nom`` float32 [B, 2] (a m/s^2, omega rad/s), and output ``u_safe``
float32 [B, 2]; normalisation is inside the graph.

``SafetyFilter.step`` takes one camera frame per control step and keeps the history:

- Before 2D steps have passed it repeats the oldest frame it has (frame t-kD is
  ``max(0, t - kD)``), exactly as the simulator's observation does.
- Frames of any size with the model's aspect ratio are resized to the model size
  (``cv2.INTER_AREA``); the output is clipped to the action box.
- Programming errors raise ``ValueError``: a frame that is not a uint8 array of
  shape (rows, columns, 3), an aspect ratio other than the model's, a command that
  is not two numbers.
- Fail-safes return ``SafetyFilter.safe_action`` = (a_min, 0): full braking,
  no turning, and warn (``FailSafeWarning``), never NaN: a NaN or inf speed or
  command, a missing frame (None), a frame stamp more than ``max_frame_gap_s``
  after the previous one (or not after it), or a non-finite model output. A missing
  frame or a gap also clears the history, which then restarts from the next frame.
  ``SafetyFilter.last_fail_safe`` names the reason (None when the model decided).
"""

from __future__ import annotations

import math
import time
import warnings
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort

SCHEMA_VERSION = 1
"""Version of the file format (input/output names, dtypes, metadata keys) this runtime reads."""
INPUT_NAMES = ("frames", "speed", "u_nom")
OUTPUT_NAMES = ("u_safe",)
INPUT_TYPES = ("tensor(uint8)", "tensor(float)", "tensor(float)")
"""onnxruntime's names of the input element types, in ``INPUT_NAMES`` order."""
HISTORY_LENGTH = 3
"""Frames per model input: t-2D, t-D, t."""
ASPECT_TOLERANCE = 0.02
"""A camera frame's width/height may differ from the model's by this fraction (resizing, not cropping)."""


@dataclass(frozen=True)
class FilterSpec:
    """Everything a runtime needs, read from the ONNX file's metadata (all values stored as strings)."""

    image_height: int
    """H, px: the model's frame height."""
    image_width: int
    """W, px: the model's frame width."""
    history_stride: int
    """D, control steps between history frames."""
    control_period_s: float
    """Control step, s (one camera frame per step)."""
    a_min: float
    """Strongest braking, m/s^2 (the safe action's acceleration)."""
    a_max: float
    """Strongest acceleration, m/s^2."""
    omega_max: float
    """|omega| bound, rad/s."""
    fov_deg: float
    """Horizontal field of view of the training camera, degrees (the robot's camera must match)."""
    max_frame_gap_s: float
    """Longest allowed time between consecutive frames, s; a longer gap means the history no longer
    holds t-2D, t-D, t, so the filter brakes and restarts the history."""
    dataset_config_hash: str
    """sha256 of the training dataset's config ('none' when untrained)."""
    package_version: str
    """dcbf version that wrote the file."""
    schema_version: int
    """File format version (``SCHEMA_VERSION``)."""
    trained: bool
    """False for an ``--untrained`` export (random weights: for latency and integration checks only)."""

    def __post_init__(self) -> None:
        if self.image_height < 1 or self.image_width < 1 or self.history_stride < 1:
            raise ValueError(f"filter metadata: image size and history_stride must be >= 1: {self}")
        if not (self.a_min < 0.0 < self.a_max and self.omega_max > 0.0):
            raise ValueError(f"filter metadata: need a_min < 0 < a_max and omega_max > 0: {self}")
        if not (self.control_period_s > 0.0 and self.max_frame_gap_s >= self.control_period_s and 0.0 < self.fov_deg < 360.0):
            raise ValueError(f"filter metadata: need control_period_s > 0, max_frame_gap_s >= control_period_s, 0 < fov_deg < 360: {self}")

    @property
    def history_steps(self) -> int:
        """Frames the runtime keeps: 2D + 1 (t-2D .. t)."""
        return (HISTORY_LENGTH - 1) * self.history_stride + 1

    def to_metadata(self) -> dict[str, str]:
        """The ONNX metadata_props: key -> string (booleans as 'true'/'false', floats round-trip exactly)."""
        out = {}
        for key, value in asdict(self).items():
            out[key] = ("true" if value else "false") if isinstance(value, bool) else repr(value) if isinstance(value, float) else str(value)
        return out

    @classmethod
    def from_metadata(cls, props: Mapping[str, str]) -> FilterSpec:
        """Parse ONNX metadata_props; ValueError naming every missing or malformed key (extra keys are kept by the file, ignored here)."""
        missing = [f.name for f in fields(cls) if f.name not in props]
        if missing:
            raise ValueError(f"filter metadata is missing key(s) {missing}; re-export the file with `dcbf export`")
        values: dict[str, object] = {}
        bad = []
        for f in fields(cls):
            text = props[f.name]
            try:
                if f.type == "bool":
                    if text not in ("true", "false"):
                        raise ValueError(text)
                    values[f.name] = text == "true"
                elif f.type == "int":
                    values[f.name] = int(text)
                elif f.type == "float":
                    values[f.name] = float(text)
                    if not math.isfinite(values[f.name]):  # type: ignore[arg-type]
                        raise ValueError(text)
                else:
                    values[f.name] = text
            except ValueError:
                bad.append(f"{f.name}={text!r} (expected {f.type})")
        if bad:
            raise ValueError(f"filter metadata has malformed value(s): {', '.join(bad)}")
        if values["schema_version"] != SCHEMA_VERSION:
            raise ValueError(f"filter file has schema_version {values['schema_version']}, this runtime reads {SCHEMA_VERSION}; use the dcbf version that wrote it")
        return cls(**values)  # type: ignore[arg-type]


METADATA_KEYS = tuple(f.name for f in fields(FilterSpec))
"""Metadata keys every filter file carries (writers may add more, e.g. ``model_config``)."""


class FailSafeWarning(RuntimeWarning):
    """The filter returned the safe action (full braking, omega 0) instead of the model's output."""


def _session_options(threads: int) -> ort.SessionOptions:
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return options


def open_session(path: str | Path, providers: Sequence[str] | None = None, threads: int = 1) -> ort.InferenceSession:
    """An onnxruntime session on ``path``: CPU unless ``providers`` asks for others (e.g. 'CUDAExecutionProvider').

    A provider that is asked for but not in this onnxruntime build raises ValueError (rather than
    silently running on the CPU, which would change the latency budget).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no filter file at {path} (write one with `dcbf export`)")
    asked = list(providers) if providers else ["CPUExecutionProvider"]
    available = ort.get_available_providers()
    absent = [p for p in asked if p not in available]
    if absent:
        raise ValueError(f"execution provider(s) {absent} not available in this onnxruntime build (available: {available})")
    try:
        return ort.InferenceSession(str(path), _session_options(threads), providers=asked)
    except Exception as err:  # onnxruntime raises its own exception types for unreadable graphs
        raise ValueError(f"onnxruntime cannot load {path}: {err}") from err


def read_spec(session: ort.InferenceSession) -> FilterSpec:
    """The file's ``FilterSpec``, read with onnxruntime; ValueError when the graph's inputs/outputs are not a filter's."""
    spec = FilterSpec.from_metadata(session.get_modelmeta().custom_metadata_map)
    inputs = session.get_inputs()
    got = [(i.name, i.type) for i in inputs]
    if got != list(zip(INPUT_NAMES, INPUT_TYPES)):
        raise ValueError(f"filter file inputs are {got}, expected {list(zip(INPUT_NAMES, INPUT_TYPES))}")
    outputs = [(o.name, o.type) for o in session.get_outputs()]
    if outputs != [("u_safe", "tensor(float)")]:
        raise ValueError(f"filter file outputs are {outputs}, expected [('u_safe', 'tensor(float)')]")
    expected = {"frames": [HISTORY_LENGTH, spec.image_height, spec.image_width, 3], "speed": [1], "u_nom": [2]}
    for i in inputs:
        if list(i.shape[1:]) != expected[i.name]:
            raise ValueError(f"filter input {i.name!r} has shape {i.shape}, expected [B, {', '.join(map(str, expected[i.name]))}] (metadata image size {spec.image_height}x{spec.image_width})")
    return spec


class SafetyFilter:
    """An exported student filter on one robot: one camera frame, speed and nominal command in, a safe command out.

    Args:
        path: the ONNX file written by ``dcbf export``.
        providers: onnxruntime execution providers in priority order (default CPU only), e.g.
            ``["CUDAExecutionProvider", "CPUExecutionProvider"]``.
        threads: intra-op CPU threads (default 1: the model is small, more threads add overhead).

    See the module docstring for the history, resizing and fail-safe rules.
    """

    def __init__(self, path: str | Path, providers: Sequence[str] | None = None, *, threads: int = 1) -> None:
        self.path = Path(path)
        self.session = open_session(self.path, providers, threads)
        self.spec = read_spec(self.session)
        self.safe_action = np.array([self.spec.a_min, 0.0])
        """(2,) the fail-safe command: full braking (a_min m/s^2), omega 0."""
        self._u_lo = np.array([self.spec.a_min, -self.spec.omega_max])
        self._u_hi = np.array([self.spec.a_max, self.spec.omega_max])
        s = self.spec
        self._feed = {
            "frames": np.zeros((1, HISTORY_LENGTH, s.image_height, s.image_width, 3), np.uint8),
            "speed": np.zeros((1, 1), np.float32),
            "u_nom": np.zeros((1, 2), np.float32),
        }
        self.last_fail_safe: str | None = None
        """Why the last ``step`` returned the safe action (None when the model's output was returned)."""
        self.reset()

    def reset(self) -> None:
        """Forget the frame history (a new episode, or after the robot was carried)."""
        self._frames: deque[np.ndarray] = deque(maxlen=self.spec.history_steps)
        self._last_stamp: float | None = None
        self.last_fail_safe = None

    @property
    def history_full(self) -> bool:
        """Whether 2D + 1 frames are in the history (before that, the oldest one stands in for t-2D and t-D)."""
        return len(self._frames) == self.spec.history_steps

    def _fail_safe(self, reason: str) -> np.ndarray:
        self.last_fail_safe = reason
        warnings.warn(f"safety filter fail-safe (full braking, omega 0): {reason}", FailSafeWarning, stacklevel=3)
        return self.safe_action.copy()

    def _check_frame(self, rgb: np.ndarray) -> np.ndarray:
        if not isinstance(rgb, np.ndarray):
            raise ValueError(f"camera frame must be a numpy uint8 array (rows, columns, 3), got {type(rgb).__name__}")
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"camera frame must have shape (rows, columns, 3) RGB, got {rgb.shape}; convert grey/BGRA frames to RGB first")
        if rgb.dtype != np.uint8:
            raise ValueError(f"camera frame must be uint8 (0..255), got {rgb.dtype}; convert with np.clip(x, 0, 255).astype(np.uint8)")
        h, w = self.spec.image_height, self.spec.image_width
        if rgb.shape[:2] == (h, w):
            return rgb.copy()  # the history must not alias a buffer the camera driver reuses
        aspect, model_aspect = rgb.shape[1] / rgb.shape[0], w / h
        if abs(aspect / model_aspect - 1.0) > ASPECT_TOLERANCE:
            raise ValueError(
                f"camera frame is {rgb.shape[1]}x{rgb.shape[0]} (aspect {aspect:.3f}), the model takes {w}x{h} (aspect {model_aspect:.3f}) "
                f"at {self.spec.fov_deg:g} deg horizontal field of view: crop the frame to the model's aspect ratio first"
            )
        return cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)

    def step(self, rgb: np.ndarray | None, speed: float, u_nom: Sequence[float], stamp_s: float | None = None) -> np.ndarray:
        """One control step: the newest camera frame, the wheel speed and the nominal command -> (2,) safe command.

        Args:
            rgb: uint8 (rows, columns, 3) RGB frame taken at this step, or None when the camera gave none.
            speed: wheel speed v, m/s.
            u_nom: nominal command (a m/s^2, omega rad/s).
            stamp_s: the frame's capture time, s, on any monotonic clock (default: ``time.monotonic()`` now).

        Returns (a, omega) in the action box, float64; ``safe_action`` on a fail-safe (see the module docstring).
        """
        u = np.asarray(u_nom, dtype=np.float64)
        if u.shape != (2,):
            raise ValueError(f"u_nom must be two numbers (a m/s^2, omega rad/s), got shape {u.shape}")
        v = np.asarray(speed, dtype=np.float64)
        if v.size != 1:
            raise ValueError(f"speed must be one number (m/s), got shape {v.shape}")
        self.last_fail_safe = None
        if rgb is None:
            self.reset()
            return self._fail_safe("no camera frame (None); the history restarts from the next frame")
        frame = self._check_frame(rgb)
        stamp = time.monotonic() if stamp_s is None else float(stamp_s)
        if not math.isfinite(stamp):
            self.reset()
            return self._fail_safe(f"frame stamp {stamp} is not finite; the history restarts from the next frame")
        previous, self._last_stamp = self._last_stamp, stamp
        if previous is not None and not (0.0 < stamp - previous <= self.spec.max_frame_gap_s):
            self._frames.clear()
            self._frames.append(frame)
            return self._fail_safe(f"frame gap {stamp - previous:.3f} s outside (0, {self.spec.max_frame_gap_s:g}] s; the history restarts from this frame")
        self._frames.append(frame)
        if not (np.isfinite(v).all() and np.isfinite(u).all()):
            return self._fail_safe(f"non-finite input: speed {float(v.reshape(-1)[0])}, u_nom {u.tolist()}")
        frames = self._feed["frames"][0]
        for j, k in enumerate(self._history_indices()):
            frames[j] = self._frames[k]
        self._feed["speed"][0, 0] = v.reshape(-1)[0]
        self._feed["u_nom"][0] = u
        out = self.session.run(OUTPUT_NAMES, self._feed)[0][0].astype(np.float64)
        if not np.isfinite(out).all():
            return self._fail_safe(f"model output {out.tolist()} is not finite")
        return np.clip(out, self._u_lo, self._u_hi)

    def history(self) -> np.ndarray:
        """uint8 (3, H, W, 3): the frames t-2D, t-D, t the next model call would see if no new frame came (for tests and logs)."""
        if not self._frames:
            raise ValueError("the history is empty: call step() with a frame first")
        return np.stack([self._frames[k] for k in self._history_indices()])

    def _history_indices(self) -> list[int]:
        """Positions of t-2D, t-D, t in the kept frames; before 2D steps the oldest kept frame stands in (as in the simulator)."""
        newest, d = len(self._frames) - 1, self.spec.history_stride
        return [max(0, newest - (HISTORY_LENGTH - 1 - j) * d) for j in range(HISTORY_LENGTH)]

"""The robot-side safety filter: one exported ONNX file run with onnxruntime, nothing else.

This module imports only numpy, onnxruntime, OpenCV and the standard library, so it
runs on a robot (a Jetson, a laptop) that has neither the simulator nor PyTorch
(`pip install dcbf` without extras). A test checks ``sys.modules``.

The file describes itself (``FilterSpec``, stored as ONNX ``metadata_props``): image
size, history stride D, control period T, action box, top speed, the range of nominal
commands the training data covered, the training camera's horizontal field of view, the
timing allowances, the training data's config hash,
versions, and whether the weights were trained. The graph has inputs ``frames`` uint8
[B, 3, H, W, 3] (RGB at t-2D, t-D, t, oldest first, rows x columns x channels as a
camera gives them), ``speed`` float32 [B, 1] (m/s) and ``u_nom`` float32 [B, 2]
(a m/s^2, omega rad/s), and output ``u_safe`` float32 [B, 2]; normalisation is inside
the graph.

``SafetyFilter.step`` takes one camera frame per control step and never raises: whatever
arrives, it returns a finite command inside the action box.

- Camera geometry (``camera_crop``): a frame of any size is centre-cropped to the model's
  view and resized to the model size (``downscale``: ``cv2.INTER_AREA``, halving first). By default the camera's
  horizontal field of view is taken to be the model's (``fov_deg``), so the crop only cuts
  rows (or columns) to the model's aspect ratio; with ``camera_hfov_deg`` a wider camera
  is cropped to the model's field of view by pinhole geometry (crop width
  ``W tan(fov_model / 2) / tan(fov_camera / 2)``). A camera narrower than the model, or
  one whose vertical field of view cannot hold the model's, cannot be mapped (ValueError
  at construction, or a fail-safe naming the reason for the frame size).
- Time, not calls: every frame has a capture stamp. The history picks the kept frames
  nearest to t-D and t-2D by stamp (t: the newest kept frame), each within
  ``stamp_tolerance_s``; until 2D periods have passed since the history (re)started the
  oldest frame stands in (as the simulator repeats frame 0). A frame closer than
  ``T - stamp_tolerance_s`` to the newest kept one is skipped, not stacked (a catch-up burst
  cannot shrink the window); the model then runs on the history it has.
- Stale frames: a frame that repeats its predecessor's stamp, or (while the robot moves
  faster than ``STILL_SPEED_MPS``) its pixels, is not fresh; more than ``max_stale_s`` of
  consecutive steps without a fresh frame (one step = T) is a frozen camera: fail-safe,
  and the history restarts from the next fresh frame. Pixels are not compared at rest,
  where a static scene legitimately gives identical frames (else a stopped robot could
  never start again).
- Speed: a reading up to ``SPEED_MARGIN`` x v_max outside [0, v_max] is clamped into it with
  an ``InputWarning`` (odometry noise: the plant itself cannot leave that range); further
  out (a wrong unit, reversing, being pushed) the model has never seen the state, so it
  is a fail-safe.
- Nominal command: the same rule. Each component of u_nom inside the range the training data
  covered (``FilterSpec.u_nom_range``, from the file) is used as it is; one outside it is clamped
  into it with an ``InputWarning`` (a Twist turned into an acceleration overshoots the box as a
  matter of course: 0.5 m/s from rest is 5 m/s^2 at T = 0.1 s); one outside it by more than
  ``U_NOM_UNIT_FACTOR`` times the range's width is a unit error upstream, and a fail-safe (the
  network would extrapolate: an untrained file commanded a = +1 m/s^2 for [1e12, -1e12]).
- Fail-safes return ``SafetyFilter.safe_action`` = (a_min, 0), the file's braking
  command: full braking, no turning, with a ``FailSafeWarning`` and the reason in
  ``SafetyFilter.last_fail_safe`` (None when the model decided): a missing or malformed
  frame, a bad stamp, a frame gap over ``max_frame_gap_s`` or a stamp going back, a
  stale camera, no frame near t-D or t-2D, a NaN/inf or malformed speed or command, a
  speed far outside [0, v_max], a command far outside the training range, a non-finite
  model output, or any error inside the step.
  A missing or malformed frame, a gap and a stale camera also restart the history.
- The model's output is clipped to the action box (the graph clips too; the runtime does
  not rely on it).

Errors at construction (no file, not a filter, a camera narrower than the model) raise
ValueError: those are start-up errors, the robot must not start.
"""

from __future__ import annotations

import logging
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

SCHEMA_VERSION = 2
"""Version of the file format (input/output names, dtypes, metadata keys) this runtime reads
(2: ``v_max``, ``head``, ``stamp_tolerance_s`` and ``max_stale_s`` added)."""
INPUT_NAMES = ("frames", "speed", "u_nom")
OUTPUT_NAMES = ("u_safe",)
INPUT_TYPES = ("tensor(uint8)", "tensor(float)", "tensor(float)")
"""onnxruntime's names of the input element types, in ``INPUT_NAMES`` order."""
HISTORY_LENGTH = 3
"""Frames per model input: t-2D, t-D, t."""
ASPECT_TOLERANCE = 0.02
"""Fraction by which a crop may miss the model's view and be resized instead (non-square pixels of up to 2 %)."""
SPEED_MARGIN = 0.1
"""A speed up to this fraction of v_max below 0 or above v_max is clamped (with a warning); further out it is a fail-safe."""
STILL_SPEED_MPS = 0.05
"""Below this speed identical frames are expected (a static scene) and do not count as stale, m/s."""
U_NOM_UNIT_FACTOR = 10.0
"""A u_nom component up to this many widths of the training range outside it is clamped (with a warning); further out
it is a unit error and a fail-safe (for the box [-2, 1] m/s^2 x [-1.5, 1.5] rad/s: a beyond [-32, 31] m/s^2, omega
beyond +-31.5 rad/s, so deg/s passed as rad/s brakes from 32 deg/s on)."""
U_NOM_RANGE_KEYS = ("u_nom_a_min", "u_nom_a_max", "u_nom_omega_min", "u_nom_omega_max")
"""Metadata keys of the training range of u_nom; files written before they existed lack them (the range is then the
action box, which bounded the nominal commands of every dataset: see ``FilterSpec.u_nom_range``)."""

_log = logging.getLogger(__name__)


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
    """T, s: control step (one camera frame per step)."""
    a_min: float
    """Strongest braking, m/s^2 (the safe action's acceleration)."""
    a_max: float
    """Strongest acceleration, m/s^2."""
    omega_max: float
    """|omega| bound, rad/s."""
    v_max: float
    """Top speed the model was trained for, m/s (baked into the graph: it sees v / v_max)."""
    fov_deg: float
    """Horizontal field of view of the training camera, degrees: the view the runtime crops a camera frame to."""
    max_frame_gap_s: float
    """Longest allowed time between consecutive frames, s (1.5 T: one dropped frame already brakes);
    a longer gap means the history no longer holds t-2D, t-D, t, so the filter brakes and restarts it."""
    stamp_tolerance_s: float
    """A history frame may be this far from t-D or t-2D, s (T / 2)."""
    max_stale_s: float
    """Longest run of steps without a fresh frame (repeated stamp, or repeated pixels while moving), s (1.5 T)."""
    head: str
    """The student's action head ('mlp'); the inputs and output are the same for every head."""
    dataset_config_hash: str
    """sha256 of the training dataset's config ('none' when untrained)."""
    package_version: str
    """dcbf version that wrote the file."""
    schema_version: int
    """File format version (``SCHEMA_VERSION``)."""
    trained: bool
    """False for an ``--untrained`` export (random weights: for latency and integration checks only)."""
    u_nom_a_min: float | None = None
    """Lowest nominal acceleration the training data covered, m/s^2 (None: the file predates the key; see ``u_nom_range``)."""
    u_nom_a_max: float | None = None
    """Highest nominal acceleration the training data covered, m/s^2."""
    u_nom_omega_min: float | None = None
    """Lowest nominal yaw rate the training data covered, rad/s."""
    u_nom_omega_max: float | None = None
    """Highest nominal yaw rate the training data covered, rad/s."""

    def __post_init__(self) -> None:
        if self.image_height < 1 or self.image_width < 1 or self.history_stride < 1:
            raise ValueError(f"filter metadata: image size and history_stride must be >= 1: {self}")
        if not (self.a_min < 0.0 < self.a_max and self.omega_max > 0.0 and self.v_max > 0.0):
            raise ValueError(f"filter metadata: need a_min < 0 < a_max, omega_max > 0 and v_max > 0: {self}")
        if not (self.control_period_s > 0.0 and self.max_frame_gap_s >= self.control_period_s and 0.0 < self.fov_deg < 180.0):
            raise ValueError(f"filter metadata: need control_period_s > 0, max_frame_gap_s >= control_period_s, 0 < fov_deg < 180: {self}")
        if not (0.0 < self.stamp_tolerance_s < self.control_period_s and self.max_stale_s >= 0.0):
            raise ValueError(f"filter metadata: need 0 < stamp_tolerance_s < control_period_s and max_stale_s >= 0: {self}")
        if not self.head:
            raise ValueError(f"filter metadata: head must name the action head: {self}")
        stored = [getattr(self, key) for key in U_NOM_RANGE_KEYS]
        if any(x is None for x in stored) and any(x is not None for x in stored):
            raise ValueError(f"filter metadata: the u_nom range needs all of {list(U_NOM_RANGE_KEYS)} or none: {self}")
        if stored[0] is not None and not (stored[0] < stored[1] and stored[2] < stored[3]):
            raise ValueError(f"filter metadata: the u_nom range needs u_nom_a_min < u_nom_a_max and u_nom_omega_min < u_nom_omega_max: {self}")

    @property
    def u_nom_range(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (2,) (a m/s^2, omega rad/s): the nominal commands the training data covered.

        From the file's ``u_nom_*`` keys; a file written before they existed gets the action box, which is what its
        training data covered: the nominal policies clip their commands to the box and augmentation draws inside it.
        """
        if self.u_nom_a_min is None:
            return np.array([self.a_min, -self.omega_max]), np.array([self.a_max, self.omega_max])
        return np.array([self.u_nom_a_min, self.u_nom_omega_min]), np.array([self.u_nom_a_max, self.u_nom_omega_max])

    @property
    def min_frame_spacing_s(self) -> float:
        """A frame closer than this to the newest kept one is skipped, s (T - stamp_tolerance_s)."""
        return self.control_period_s - self.stamp_tolerance_s

    def to_metadata(self) -> dict[str, str]:
        """The ONNX metadata_props: key -> string (booleans as 'true'/'false', floats round-trip exactly; an unset u_nom range is left out)."""
        out = {}
        for key, value in asdict(self).items():
            if value is None:
                continue
            out[key] = ("true" if value else "false") if isinstance(value, bool) else repr(value) if isinstance(value, float) else str(value)
        return out

    @classmethod
    def from_metadata(cls, props: Mapping[str, str]) -> FilterSpec:
        """Parse ONNX metadata_props; ValueError naming every missing or malformed key (extra keys are kept by the file, ignored here).

        The u_nom range keys (``U_NOM_RANGE_KEYS``) may be absent (files written before them): they are then None.
        """
        if "schema_version" in props and props["schema_version"] != str(SCHEMA_VERSION):
            raise ValueError(f"filter file has schema_version {props['schema_version']}, this runtime reads {SCHEMA_VERSION}; re-export it with `dcbf export`")
        missing = [f.name for f in fields(cls) if f.name not in props and f.name not in U_NOM_RANGE_KEYS]
        if missing:
            raise ValueError(f"filter metadata is missing key(s) {missing}; re-export the file with `dcbf export`")
        values: dict[str, object] = {}
        bad = []
        for f in fields(cls):
            if f.name not in props:
                continue  # an optional key (checked above)
            text = props[f.name]
            try:
                if f.type == "bool":
                    if text not in ("true", "false"):
                        raise ValueError(text)
                    values[f.name] = text == "true"
                elif f.type == "int":
                    values[f.name] = int(text)
                elif f.type in ("float", "float | None"):
                    values[f.name] = float(text)
                    if not math.isfinite(values[f.name]):  # type: ignore[arg-type]
                        raise ValueError(text)
                else:
                    values[f.name] = text
            except ValueError:
                bad.append(f"{f.name}={text!r} (expected {f.type})")
        if bad:
            raise ValueError(f"filter metadata has malformed value(s): {', '.join(bad)}")
        return cls(**values)  # type: ignore[arg-type]


METADATA_KEYS = tuple(f.name for f in fields(FilterSpec))
"""Metadata keys every file ``dcbf export`` writes carries (writers may add more, e.g. ``model_config``); the runtime
also reads older files without ``U_NOM_RANGE_KEYS``."""


class FailSafeWarning(RuntimeWarning):
    """The filter returned the safe action (full braking, omega 0) instead of the model's output."""


class InputWarning(RuntimeWarning):
    """An input was out of range and was clamped (the model's output was still used)."""


# ------------------------------------------------------------------------------------------ camera geometry


@dataclass(frozen=True)
class CameraCrop:
    """The region of a camera frame that shows the model's view: columns x0 .. x0+width, rows y0 .. y0+height, px."""

    camera_width: int
    camera_height: int
    x0: int
    y0: int
    width: int
    height: int
    camera_hfov_deg: float
    """The camera's horizontal field of view the crop was computed for, degrees."""
    hfov_assumed: bool
    """True when no camera field of view was given and the model's was assumed."""

    def apply(self, rgb: np.ndarray) -> np.ndarray:
        """The crop of ``rgb`` (a view, no copy)."""
        return rgb[self.y0 : self.y0 + self.height, self.x0 : self.x0 + self.width]

    def describe(self, spec: FilterSpec) -> str:
        source = "assumed to be the model's; pass camera_hfov_deg (--camera-hfov) if it differs" if self.hfov_assumed else "given"
        hfov = f"{self.camera_hfov_deg:g} deg horizontal field of view ({source})"
        crop = "no crop" if (self.width, self.height) == (self.camera_width, self.camera_height) else f"centre crop {self.width}x{self.height} at column {self.x0}, row {self.y0}"
        return (f"camera frames {self.camera_width}x{self.camera_height} px at {hfov}: {crop}, resized to the model's "
                f"{spec.image_width}x{spec.image_height} px at {spec.fov_deg:g} deg")


def _width_ratio(spec: FilterSpec, camera_hfov_deg: float) -> float:
    """Crop width / camera width that shows the model's horizontal field of view (pinhole camera, centred principal point)."""
    if not (0.0 < camera_hfov_deg < 180.0):
        raise ValueError(f"camera horizontal field of view must be in (0, 180) degrees, got {camera_hfov_deg}")
    ratio = math.tan(math.radians(spec.fov_deg) / 2.0) / math.tan(math.radians(camera_hfov_deg) / 2.0)
    if ratio > 1.0 + ASPECT_TOLERANCE:
        raise ValueError(
            f"the camera's horizontal field of view ({camera_hfov_deg:g} deg) is narrower than the model's ({spec.fov_deg:g} deg): "
            f"the model would see a magnified, cut-down view it was not trained on; use a camera at least {spec.fov_deg:g} deg wide "
            f"or a filter exported for this camera"
        )
    return min(ratio, 1.0)


def camera_crop(width: int, height: int, spec: FilterSpec, camera_hfov_deg: float | None = None) -> CameraCrop:
    """The centre crop of a ``width`` x ``height`` camera frame that shows the model's view.

    The crop width is ``width * tan(fov_model / 2) / tan(fov_camera / 2)`` (the camera's focal length
    in px is ``(width / 2) / tan(fov_camera / 2)``), its height that width over the model's aspect ratio
    (square pixels). ``camera_hfov_deg`` None assumes the camera's field of view is the model's, so
    only the aspect ratio is cropped. ValueError when the camera is narrower than the model
    (horizontally, or vertically once cropped), beyond ``ASPECT_TOLERANCE``.
    """
    assumed = camera_hfov_deg is None
    hfov = spec.fov_deg if camera_hfov_deg is None else float(camera_hfov_deg)
    ratio = _width_ratio(spec, hfov)
    crop_w = width * ratio
    crop_h = crop_w * spec.image_height / spec.image_width
    if crop_h > height * (1.0 + ASPECT_TOLERANCE):
        model_vfov = math.degrees(2.0 * math.atan(math.tan(math.radians(spec.fov_deg) / 2.0) * spec.image_height / spec.image_width))
        raise ValueError(
            f"a {width}x{height} camera frame at {hfov:g} deg horizontal field of view is too flat for the model's "
            f"{spec.image_width}x{spec.image_height} view ({spec.fov_deg:g} deg x {model_vfov:.1f} deg): it would need {crop_h:.0f} rows; "
            f"use a camera with a taller view or a filter exported for this camera"
        )
    w = min(width, max(1, round(crop_w)))
    h = min(height, max(1, round(crop_h)))
    return CameraCrop(width, height, (width - w) // 2, (height - h) // 2, w, h, hfov, assumed)


def downscale(view: np.ndarray, width: int, height: int) -> np.ndarray:
    """``view`` resized to ``width`` x ``height`` with ``cv2.INTER_AREA``, halving first while it is at least 4x larger.

    Each halving is a 2x2 box average (OpenCV's fast path; an odd last row or column is dropped), so the
    result is the area average up to uint8 rounding at each level and a shift of under half a model
    pixel, at about a quarter of the cost of one INTER_AREA step from a 720p crop (which alone takes
    longer than the model).
    """
    while view.shape[1] >= 4 * width and view.shape[0] >= 4 * height:
        h2, w2 = view.shape[0] // 2, view.shape[1] // 2
        view = cv2.resize(view[: 2 * h2, : 2 * w2], (w2, h2), interpolation=cv2.INTER_AREA)
    return cv2.resize(view, (width, height), interpolation=cv2.INTER_AREA)


# ------------------------------------------------------------------------------------------ sessions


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


# ------------------------------------------------------------------------------------------ the filter


class _Brake(Exception):
    """Internal: this step returns the fail-safe command for ``reason``."""

    def __init__(self, reason: str, restart: bool = False):
        super().__init__(reason)
        self.reason, self.restart = reason, restart


class SafetyFilter:
    """An exported student filter on one robot: one camera frame, speed and nominal command in, a safe command out.

    Args:
        path: the ONNX file written by ``dcbf export``.
        providers: onnxruntime execution providers in priority order (default CPU only), e.g.
            ``["CUDAExecutionProvider", "CPUExecutionProvider"]``.
        threads: intra-op CPU threads (default 1: the model is small, more threads add overhead).
        camera_hfov_deg: the camera's horizontal field of view, degrees; frames are cropped to the
            model's (``spec.fov_deg``). None (default) assumes the camera's is the model's. A narrower
            camera raises ValueError.

    See the module docstring for the crop, the history, the timing and the fail-safe rules.
    """

    def __init__(self, path: str | Path, providers: Sequence[str] | None = None, *, threads: int = 1, camera_hfov_deg: float | None = None) -> None:
        self.path = Path(path)
        self.session = open_session(self.path, providers, threads)
        self.spec = read_spec(self.session)
        s = self.spec
        if camera_hfov_deg is not None:
            _width_ratio(s, float(camera_hfov_deg))  # a narrower camera is a start-up error
        self.camera_hfov_deg = camera_hfov_deg
        self.safe_action = np.array([s.a_min, 0.0])
        """(2,) the fail-safe command: full braking (a_min m/s^2), omega 0."""
        self._u_lo = np.array([s.a_min, -s.omega_max])
        self._u_hi = np.array([s.a_max, s.omega_max])
        self._u_nom_lo, self._u_nom_hi = s.u_nom_range
        self._u_nom_margin = U_NOM_UNIT_FACTOR * (self._u_nom_hi - self._u_nom_lo)
        self._feed = {
            "frames": np.zeros((1, HISTORY_LENGTH, s.image_height, s.image_width, 3), np.uint8),
            "speed": np.zeros((1, 1), np.float32),
            "u_nom": np.zeros((1, 2), np.float32),
        }
        self._window_s = (HISTORY_LENGTH - 1) * s.history_stride * s.control_period_s
        self._stale_steps_allowed = int(math.floor(s.max_stale_s / s.control_period_s + 1e-9))
        self.crop: CameraCrop | None = None
        """The crop of the last camera frame size seen (None before the first frame)."""
        self.last_fail_safe: str | None = None
        """Why the last ``step`` returned the safe action (None when the model's output was returned)."""
        self.last_warning: str | None = None
        """What the last ``step`` clamped (None when nothing was), e.g. a speed just above v_max."""
        self.reset()

    def reset(self) -> None:
        """Forget the frame history and the camera's last stamp (a new episode, or after the robot was carried)."""
        self._restart_history()
        self._seen_stamp: float | None = None
        self._seen_pixels: np.ndarray | None = None
        self._stale_steps = 0
        self.last_fail_safe = None
        self.last_warning = None

    def _restart_history(self) -> None:
        self._frames: deque[tuple[float, np.ndarray]] = deque()
        self._start_stamp = math.nan

    @property
    def history_full(self) -> bool:
        """Whether the kept frames span 2D periods (before that, the oldest one stands in for t-2D and t-D)."""
        return bool(self._frames) and self._frames[-1][0] - self._window_s >= self._start_stamp - 1e-9

    def brake(self, reason: str) -> np.ndarray:
        """The fail-safe command (``safe_action``: full braking, omega 0) for ``reason``: recorded in ``last_fail_safe``
        and warned (``FailSafeWarning``). For a robot loop's own errors (camera driver, odometry), so it still commands."""
        self.last_fail_safe = reason
        warnings.warn(f"safety filter fail-safe (full braking, omega 0): {reason}", FailSafeWarning, stacklevel=2)
        return self.safe_action.copy()

    def step(self, rgb: np.ndarray | None, speed: float, u_nom: Sequence[float], stamp_s: float | None = None) -> np.ndarray:
        """One control step: the newest camera frame, the wheel speed and the nominal command -> (2,) safe command.

        Args:
            rgb: uint8 (rows, columns, 3) RGB frame, any size, or None when the camera gave none.
            speed: wheel speed v, m/s.
            u_nom: nominal command (a m/s^2, omega rad/s).
            stamp_s: the frame's capture time, s, on any monotonic clock (default: ``time.monotonic()`` now,
                which is the call's time, not the capture's: pass the driver's stamp where there is one).

        Returns (a, omega) in the action box, float64; never raises, never NaN: ``safe_action`` on a
        fail-safe, with the reason in ``last_fail_safe`` (see the module docstring).
        """
        self.last_fail_safe = None
        self.last_warning = None
        try:
            return self._step(rgb, speed, u_nom, stamp_s)
        except _Brake as why:
            if why.restart:
                self._restart_history()
            return self.brake(why.reason)
        except Exception as err:  # never stop commanding: an error in here (or in onnxruntime) brakes
            self._restart_history()
            return self.brake(f"error in the filter step ({type(err).__name__}: {err}); the history restarts")

    def _step(self, rgb, speed, u_nom, stamp_s) -> np.ndarray:
        s = self.spec
        small = self._model_frame(rgb)
        stamp = time.monotonic() if stamp_s is None else _number(stamp_s, "frame stamp")
        if not math.isfinite(stamp):
            raise _Brake(f"frame stamp {stamp} is not finite; the history restarts from the next frame", restart=True)
        v = _number(speed, "speed")
        try:
            u = np.asarray(u_nom, dtype=np.float64)
        except (TypeError, ValueError):
            u = None
        self._admit(small, stamp, moving=math.isfinite(v) and v > STILL_SPEED_MPS)
        if u is None or u.shape != (2,):
            raise _Brake(f"u_nom must be two numbers (a m/s^2, omega rad/s), got {u_nom!r}")
        if not (math.isfinite(v) and np.isfinite(u).all()):
            raise _Brake(f"non-finite input: speed {v}, u_nom {u.tolist()}")
        v = self._speed_in_range(v)
        u = self._u_nom_in_range(u)
        frames = self._feed["frames"][0]
        for j, frame in enumerate(self._select()):
            frames[j] = frame
        self._feed["speed"][0, 0] = v
        self._feed["u_nom"][0] = u
        out = self.session.run(OUTPUT_NAMES, self._feed)[0][0].astype(np.float64)
        if out.shape != (2,) or not np.isfinite(out).all():
            raise _Brake(f"model output {out.tolist()} is not finite (or not two numbers)")
        return np.clip(out, self._u_lo, self._u_hi)

    def _model_frame(self, rgb) -> np.ndarray:
        """The camera frame mapped to the model's view and size (a new array: the history never aliases a driver's buffer)."""
        if rgb is None:
            raise _Brake("no camera frame (None); the history restarts from the next frame", restart=True)
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8 or 0 in rgb.shape:
            what = f"{rgb.dtype} array of shape {rgb.shape}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
            raise _Brake(f"camera frame must be a uint8 RGB array (rows, columns, 3), got a {what}; the history restarts from the next frame", restart=True)
        rows, cols = rgb.shape[:2]
        crop = self.crop
        if crop is None or (crop.camera_width, crop.camera_height) != (cols, rows):
            try:
                crop = camera_crop(cols, rows, self.spec, self.camera_hfov_deg)
            except ValueError as err:
                raise _Brake(str(err), restart=True) from None
            self.crop = crop
            _log.info("%s", crop.describe(self.spec))
        h, w = self.spec.image_height, self.spec.image_width
        view = crop.apply(rgb)
        if view.shape[:2] == (h, w):
            return view.copy()
        return downscale(view, w, h)

    def _admit(self, small: np.ndarray, stamp: float, moving: bool) -> None:
        """Keep ``small`` in the history, skip it, or brake (gap, stamp back in time, stale camera)."""
        s = self.spec
        same_stamp = stamp == self._seen_stamp
        same_pixels = moving and self._seen_pixels is not None and np.array_equal(small, self._seen_pixels)
        repeated = same_stamp or same_pixels
        self._stale_steps = self._stale_steps + 1 if repeated else 0
        self._seen_stamp, self._seen_pixels = stamp, small
        if self._stale_steps > self._stale_steps_allowed:
            what = "stamp" if same_stamp else "pixels, while moving,"
            raise _Brake(
                f"stale camera: {self._stale_steps} steps without a fresh frame (the same {what} as the one before), more than "
                f"max_stale_s {s.max_stale_s:g} s allows; the history restarts from the next fresh frame",
                restart=True,
            )
        if not self._frames:
            if repeated:
                raise _Brake("stale camera: waiting for a fresh frame to restart the history")
            self._frames.append((stamp, small))
            self._start_stamp = stamp
            return
        dt = stamp - self._frames[-1][0]
        if dt < 0.0 or dt > s.max_frame_gap_s:
            self._restart_history()
            self._frames.append((stamp, small))
            self._start_stamp = stamp
            raise _Brake(f"frame gap {dt:.3f} s outside [0, {s.max_frame_gap_s:g}] s; the history restarts from this frame")
        if dt < s.min_frame_spacing_s:
            return  # too close to the newest kept frame (a burst, or a repeat within the allowance): skipped, not stacked
        self._frames.append((stamp, small))
        oldest_target = stamp - self._window_s
        while len(self._frames) > 1 and self._frames[1][0] <= oldest_target:
            self._frames.popleft()  # the next frame is nearer to every target from now on

    def _select(self) -> list[np.ndarray]:
        """The kept frames nearest to t-2D, t-D, t (t: the newest kept frame); before 2D periods the oldest stands in."""
        s = self.spec
        t = self._frames[-1][0]
        out = []
        for k in range(HISTORY_LENGTH - 1, -1, -1):
            target = t - k * s.history_stride * s.control_period_s
            if target < self._start_stamp:
                out.append(self._frames[0][1])
                continue
            stamp, frame = min(self._frames, key=lambda f: abs(f[0] - target))
            if abs(stamp - target) > s.stamp_tolerance_s:
                raise _Brake(f"no frame within {s.stamp_tolerance_s:g} s of t-{k}D (nearest {stamp - target:+.3f} s off): the frame stamps are too irregular")
            out.append(frame)
        return out

    def _speed_in_range(self, v: float) -> float:
        v_max, margin = self.spec.v_max, SPEED_MARGIN * self.spec.v_max
        if 0.0 <= v <= v_max:
            return v
        if -margin <= v <= v_max + margin:
            clamped = min(max(v, 0.0), v_max)
            self.last_warning = f"speed {v:.4g} m/s clamped to {clamped:g} (the model knows [0, {v_max:g}] m/s)"
            warnings.warn("speed outside [0, v_max] clamped (see SafetyFilter.last_warning)", InputWarning, stacklevel=4)
            return clamped
        raise _Brake(f"speed {v:.4g} m/s is outside [0, {v_max:g}] m/s by more than {margin:g} m/s: a state the model never saw (wrong unit? reversing?)")

    def _u_nom_in_range(self, u: np.ndarray) -> np.ndarray:
        lo, hi = self._u_nom_lo, self._u_nom_hi
        if ((lo <= u) & (u <= hi)).all():
            return u
        ranges = f"a [{lo[0]:g}, {hi[0]:g}] m/s^2, omega [{lo[1]:g}, {hi[1]:g}] rad/s"
        if ((u < lo - self._u_nom_margin) | (u > hi + self._u_nom_margin)).any():
            raise _Brake(f"u_nom ({u[0]:.4g}, {u[1]:.4g}) is outside the range the training data covered ({ranges}) by more than "
                         f"{U_NOM_UNIT_FACTOR:g} times its width: a unit error upstream?")
        clamped = np.clip(u, lo, hi)
        note = f"u_nom ({u[0]:.4g}, {u[1]:.4g}) clamped to ({clamped[0]:g}, {clamped[1]:g}) (the training data covered {ranges})"
        self.last_warning = note if self.last_warning is None else f"{self.last_warning}; {note}"
        warnings.warn("u_nom outside the training range clamped (see SafetyFilter.last_warning)", InputWarning, stacklevel=4)
        return clamped

    def history(self) -> np.ndarray:
        """uint8 (3, H, W, 3): the frames t-2D, t-D, t the next model call would see if no new frame came (for tests and logs)."""
        if not self._frames:
            raise ValueError("the history is empty: call step() with a frame first")
        try:
            return np.stack(self._select())
        except _Brake as why:
            raise ValueError(why.reason) from None


def _number(x, what: str) -> float:
    """``x`` as a float (a one-element array too); a _Brake naming ``what`` when it is not one number."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise _Brake(f"{what} must be one number, got {x!r}") from None
    if a.size != 1:
        raise _Brake(f"{what} must be one number, got shape {a.shape}")
    return float(a.reshape(-1)[0])

"""Adapter for a ViNT-style image-goal navigation policy exported by the user (TorchScript or ONNX).

Real ViNT weights cannot be fetched here, so the adapter fixes the contract of
the exported model and the tests build small models that honour it.

Model contract (what ``load_waypoint_model`` accepts):

- Input 1, ``obs_images``: float32 [1, 3 * (context_size + 1), H, W]. The
  ``context_size`` past frames and the current frame, oldest first, stacked
  along channels (RGB per frame), each resized to H x W (bilinear, no crop),
  scaled to [0, 1] and normalised with the ImageNet mean (0.485, 0.456, 0.406)
  and std (0.229, 0.224, 0.225) per channel. Past frames are
  ``context_stride_steps`` control steps apart; before the history is full the
  oldest frame repeats.
- Input 2, ``goal_image``: float32 [1, 3, H, W], the goal view, same
  normalisation.
- Output, ``waypoints``: float32 [1, 5, 2] or [1, 5, 4]: five future
  waypoints (x forward, y left [, cos, sin of the heading there]) in the robot
  frame R at the current step, in units of the waypoint spacing
  ``max_v / rate_hz`` metres (ViNT's ``normalize=True``). A TorchScript model
  may return a tuple like ViNT's ``forward`` (distance, waypoints): the last
  element is taken. An ONNX model's output named ``waypoints`` is taken, else its
  last output.
- Defaults match ViNT: H x W = 64 x 85, context_size = 5.

Command mapping (ViNT's deployment PD controller, then our acceleration
reference): take waypoint ``waypoint_index`` (default 2, the third),
(dx, dy) = its (x, y) times max_v / rate_hz (m), dt = 1 / rate_hz (s):

- |dx|, |dy| < eps: v = 0, omega = atan2(sin, cos) / dt (heading given), else 0;
- |dx| < eps: v = 0, omega = sign(dy) * pi / (2 dt);
- otherwise v = dx / dt, omega = atan(dy / dx) / dt;

then v is clipped to [0, max_v], omega to [-omega_max, omega_max], and
a = (v - v_measured) / speed_tau_s clipped to [a_min, a_max].

The goal image is rendered in the trial's scene with the robot's camera at the
goal position, facing along the start-to-goal direction.
"""

from __future__ import annotations

import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.base import speed_tracking_accel
from teacher_drake.world.render import SceneRenderer, fov_y_from_x, robot_camera_pose
from teacher_drake.world.robot import clip_command, wrap_angle
from teacher_drake.world.scene import CameraConfig, Scene, load_scene

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
NUM_WAYPOINTS = 5


@dataclass(frozen=True)
class VintConfig:
    image_height: int = 64
    """H of the model's input images, px."""
    image_width: int = 85
    """W of the model's input images, px."""
    context_size: int = 5
    """Past frames given besides the current one."""
    context_stride_steps: int = 3
    """Control steps between context frames (3 at 10 Hz = 0.3 s; ViNT was trained at 4 Hz = 0.25 s)."""
    waypoint_index: int = 2
    """Which of the five waypoints the controller steers to (ViNT's default: the third)."""
    max_v: float = 0.8
    """Speed bound of the mapping and the waypoint-spacing scale max_v / rate_hz, m/s."""
    rate_hz: float = 4.0
    """Waypoint rate: consecutive waypoints are 1 / rate_hz s apart, Hz."""
    speed_tau_s: float = 0.3
    """Time constant of the acceleration reference a = (v_cmd - v) / tau, s."""
    eps: float = 1e-8
    """|dx|, |dy| below this count as zero, m."""

    def __post_init__(self) -> None:
        if self.image_height < 1 or self.image_width < 1 or self.context_size < 0 or self.context_stride_steps < 1:
            raise ValueError(f"invalid ViNT image/context config: {self}")
        if not 0 <= self.waypoint_index < NUM_WAYPOINTS:
            raise ValueError(f"waypoint_index must be in [0, {NUM_WAYPOINTS}), got {self.waypoint_index}")
        if self.max_v <= 0 or self.rate_hz <= 0 or self.speed_tau_s <= 0:
            raise ValueError(f"max_v, rate_hz and speed_tau_s must be positive: {self}")


def waypoint_to_velocity(waypoint: np.ndarray, config: VintConfig, limits: RobotLimits) -> tuple[float, float]:
    """ViNT's PD controller: a normalised waypoint (2,) or (4,) in R -> (v m/s, omega rad/s), clipped."""
    waypoint = np.asarray(waypoint, dtype=float).reshape(-1)
    if waypoint.shape not in ((2,), (4,)) or not np.all(np.isfinite(waypoint)):
        raise ValueError(f"a waypoint is 2 or 4 finite numbers, got {waypoint!r}")
    dt = 1.0 / config.rate_hz
    dx, dy = waypoint[:2] * (config.max_v / config.rate_hz)
    if abs(dx) < config.eps and abs(dy) < config.eps:
        v = 0.0
        omega = float(wrap_angle(np.arctan2(waypoint[3], waypoint[2]))) / dt if len(waypoint) == 4 else 0.0
    elif abs(dx) < config.eps:
        v = 0.0
        omega = float(np.sign(dy)) * np.pi / (2.0 * dt)
    else:
        v = dx / dt
        omega = float(np.arctan(dy / dx)) / dt
    return float(np.clip(v, 0.0, config.max_v)), float(np.clip(omega, -limits.omega_max, limits.omega_max))


def waypoints_to_command(waypoints: np.ndarray, speed: float, config: VintConfig, limits: RobotLimits) -> np.ndarray:
    """Model output (5, 2|4) and measured speed v (m/s) -> (2,) command (a m/s^2, omega rad/s)."""
    waypoints = np.asarray(waypoints)
    if waypoints.ndim != 2 or waypoints.shape[0] != NUM_WAYPOINTS or waypoints.shape[1] not in (2, 4):
        raise ValueError(f"expected waypoints ({NUM_WAYPOINTS}, 2) or ({NUM_WAYPOINTS}, 4), got {waypoints.shape}")
    v_cmd, omega = waypoint_to_velocity(waypoints[config.waypoint_index], config, limits)
    return clip_command(np.array([speed_tracking_accel(v_cmd, speed, config.speed_tau_s, limits), omega]), limits)


def preprocess(images: np.ndarray, config: VintConfig) -> np.ndarray:
    """uint8 RGB (K, h, w, 3) -> float32 [1, 3K, H, W] resized (bilinear), scaled to [0, 1], ImageNet-normalised."""
    import torch

    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise ValueError(f"expected uint8 RGB images (K, h, w, 3), got {images.dtype} {images.shape}")
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255.0
    x = torch.nn.functional.interpolate(x, size=(config.image_height, config.image_width), mode="bilinear", align_corners=False)
    x = (x - torch.from_numpy(IMAGENET_MEAN)[:, None, None]) / torch.from_numpy(IMAGENET_STD)[:, None, None]
    return x.reshape(1, -1, config.image_height, config.image_width).numpy()


WaypointModel = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(obs_images [1, 3(C+1), H, W], goal_image [1, 3, H, W]) -> waypoints (5, 2|4), all float32."""


def load_waypoint_model(path: str | Path, config: VintConfig = VintConfig()) -> WaypointModel:
    """Load a TorchScript (any suffix but .onnx) or ONNX (.onnx) model honouring the contract above.

    Raises ValueError when the file is missing or not a model of either kind, or when the
    ONNX graph declares fixed input sizes that disagree with ``config``.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such ViNT model file")
    if path.suffix == ".onnx":
        return _load_onnx(path, config)
    return _load_torchscript(path)


def _load_torchscript(path: Path) -> WaypointModel:
    import torch

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # torch marks TorchScript deprecated; it is the exchange format here
            module = torch.jit.load(str(path), map_location="cpu")
    except RuntimeError as err:
        raise ValueError(f"{path}: not a TorchScript model ({err.__class__.__name__}); ONNX files need the .onnx suffix") from None
    module.eval()

    def run(obs_images: np.ndarray, goal_image: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = module(torch.from_numpy(obs_images), torch.from_numpy(goal_image))
        if isinstance(out, (tuple, list)):
            out = out[-1]
        return _check_output(np.asarray(out.detach().numpy()), path)

    return run


def _load_onnx(path: Path, config: VintConfig) -> WaypointModel:
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    try:
        session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception classes for a bad file
        raise ValueError(f"{path}: not a loadable ONNX model: {err}") from None
    inputs = session.get_inputs()
    if len(inputs) != 2:
        raise ValueError(f"{path}: expected 2 inputs (obs_images, goal_image), found {[i.name for i in inputs]}")
    expected = (
        (1, 3 * (config.context_size + 1), config.image_height, config.image_width),
        (1, 3, config.image_height, config.image_width),
    )
    for spec, want in zip(inputs, expected):
        fixed = [(d, w) for d, w in zip(spec.shape, want) if isinstance(d, int)]
        if len(spec.shape) != 4 or any(d != w for d, w in fixed):
            raise ValueError(f"{path}: input {spec.name!r} has shape {spec.shape}, the config expects {list(want)}")
    outputs = [o.name for o in session.get_outputs()]
    output = "waypoints" if "waypoints" in outputs else outputs[-1]
    names = [i.name for i in inputs]

    def run(obs_images: np.ndarray, goal_image: np.ndarray) -> np.ndarray:
        (out,) = session.run([output], {names[0]: obs_images, names[1]: goal_image})
        return _check_output(np.asarray(out), path)

    return run


def _check_output(out: np.ndarray, path: Path) -> np.ndarray:
    if out.shape not in ((1, NUM_WAYPOINTS, 2), (1, NUM_WAYPOINTS, 4)):
        raise ValueError(f"{path}: model returned waypoints of shape {out.shape}, expected (1, {NUM_WAYPOINTS}, 2) or (1, {NUM_WAYPOINTS}, 4)")
    return out[0].astype(np.float64)


GoalRenderer = Callable[[object, np.ndarray], np.ndarray]
"""(trial, camera pose (x m, y m, psi rad) in W) -> uint8 (h, w, 3) RGB view from the robot's camera."""


def goal_pose(trial) -> np.ndarray:
    """(x, y, psi) in W: at the trial's goal, facing along the start-to-goal direction (m, rad)."""
    start = np.asarray(trial.start, dtype=float)[:2]
    goal = np.asarray(trial.goal, dtype=float)[:2]
    d = goal - start
    return np.array([goal[0], goal[1], np.arctan2(d[1], d[0])])


class SceneGoalRenderer:
    """Goal images from the robot's camera in a scene's static geometry (no human in view).

    With ``scene`` (and its ``folder``) it renders that scene; without, the scene named by
    ``trial.scene`` (loaded once per name). ``camera`` defaults to the scene's camera.
    """

    def __init__(self, scene: Scene | None = None, folder: str | Path | None = None, camera: CameraConfig | None = None):
        if (scene is None) != (folder is None):
            raise ValueError("SceneGoalRenderer: give both scene and folder, or neither")
        self._fixed = (scene, Path(folder)) if scene is not None else None
        self._camera = camera
        self._renderers: dict[str, tuple[SceneRenderer, CameraConfig]] = {}

    def __call__(self, trial, pose: np.ndarray) -> np.ndarray:
        if trial.scene not in self._renderers:
            scene, folder = self._fixed if self._fixed is not None else load_scene(trial.scene)
            self._renderers[trial.scene] = (SceneRenderer(scene, folder), self._camera or scene.camera)
        renderer, cam = self._renderers[trial.scene]
        X_WC = robot_camera_pose(*np.asarray(pose, dtype=float), cam.mount_forward_m, cam.mount_height_m, np.deg2rad(cam.pitch_deg))
        return renderer.render(X_WC, cam.width, cam.height, fov_y_from_x(np.deg2rad(cam.fov_x_deg), cam.width, cam.height))


class VintPolicy:
    """A ViNT-style model behind the nominal-policy interface. Reads only ``obs.robot`` (frames, speed)."""

    name = "vint"

    def __init__(
        self,
        model: str | Path | WaypointModel,
        goal_renderer: GoalRenderer,
        config: VintConfig = VintConfig(),
        limits: RobotLimits = RobotLimits(),
    ):
        self.config = config
        self.limits = limits
        self.model = load_waypoint_model(model, config) if isinstance(model, (str, Path)) else model
        self.goal_renderer = goal_renderer
        self._goal: np.ndarray | None = None
        self._history: deque[np.ndarray] = deque(maxlen=config.context_size * config.context_stride_steps + 1)

    def reset(self, trial) -> None:
        """Render the goal image for this trial and clear the frame history."""
        self._goal = preprocess(self.goal_renderer(trial, goal_pose(trial))[None], self.config)
        self._history.clear()

    def context(self) -> np.ndarray:
        """uint8 (context_size + 1, h, w, 3): past frames ``context_stride_steps`` apart and the current one, oldest first."""
        history = list(self._history)
        stride = self.config.context_stride_steps
        picks = [max(0, len(history) - 1 - k * stride) for k in range(self.config.context_size, -1, -1)]
        return np.stack([history[i] for i in picks])

    def act(self, obs) -> np.ndarray:
        if self._goal is None:
            raise RuntimeError("VintPolicy.act called before reset(trial)")
        self._history.append(np.asarray(obs.robot.frames)[-1])
        waypoints = self.model(preprocess(self.context(), self.config), self._goal)
        return waypoints_to_command(waypoints, obs.robot.speed, self.config, self.limits)

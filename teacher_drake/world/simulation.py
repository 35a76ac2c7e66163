"""The simulated world: a scene, the unicycle robot with its RGB camera, and the walking human.

One control step (``history.control_period_s``, 10 Hz by default) holds the
command over the physics steps inside it (``physics_dt_s``, 20 Hz): each
physics step integrates the robot exactly, moves the human, and measures the
robot-static and robot-human surface distances (collision = distance <= 0).
After the control step the camera renders one frame (Drake SceneGraph,
RenderEngineVtk) and the observation is assembled: what the robot sees
(``Observation.robot``) and what only the teacher sees (``Observation.privileged``).

Distances and rays use the exact 2-D footprint queries of
``scene_geometry.Footprints`` (every obstacle is a vertical prism), tested
against Drake's queries; the human's visibility and image box are
``visibility.human_view`` (body points against the obstacles' prisms).
Frames: W world; R robot (x forward, y left); C camera (+z forward, +x right, +y down).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from teacher_drake.world.drake_scene import DrakeScene, RenderStyle
from teacher_drake.world.human import HumanWalker
from teacher_drake.world.human_body import HumanBody, body_shape
from teacher_drake.limits import STOPPED_SPEED_MPS, RobotLimits
from teacher_drake.observation import HISTORY_LENGTH, HistoryConfig, Observation, PrivilegedObservation, RobotObservation
from teacher_drake.world.randomization import DomainRandomization, sample_style
from teacher_drake.world.render import fov_y_from_x, robot_camera_pose
from teacher_drake.world.robot import clip_command, integrate, wrap_angle
from teacher_drake.world.scene import CameraConfig, Scene, load_scene
from teacher_drake.world.scenarios import Trial
from teacher_drake.world.scene_geometry import Footprints
from teacher_drake.world.visibility import HumanView, Occluders, human_view



@dataclass(frozen=True)
class WorldConfig:
    """How the world is simulated. Units SI."""

    physics_dt_s: float = 0.05
    """Physics step, s (20 Hz). Must divide the control period."""
    history: HistoryConfig = field(default_factory=HistoryConfig)
    """Control period (10 Hz) and the frame-history stride D."""
    limits: RobotLimits = field(default_factory=RobotLimits)
    n_rays: int = 32
    """Static-geometry rays across the camera's horizontal field of view."""
    camera: CameraConfig | None = None
    """Overrides the scene's camera (image size, field of view, mount) when given."""
    render: bool = True
    """Render RGB frames; False leaves ``frames`` black (teacher-only runs, faster)."""
    time_limit_s: float = 50.0
    """Episode timeout, s."""
    goal_tolerance_m: float = 1.0
    """Success radius around the goal, m."""
    randomization: DomainRandomization = field(default_factory=DomainRandomization)
    """Sim-to-real appearance randomisation; off by default (evaluation)."""
    human_avoids_stopped_robot: bool = True
    """The human steers around the robot while it is at rest (speed < ``STOPPED_SPEED_MPS``), as a
    pedestrian walks around any standing obstacle; it never reacts to a moving robot."""
    distances: str = "footprints"
    """Robot surface distances from 'footprints' (exact 2-D disc/prism geometry, ~20 us) or 'drake'
    (SceneGraph ComputeSignedDistancePairwiseClosestPoints, the reference; slow in deep penetration)."""

    def __post_init__(self) -> None:
        ratio = self.history.control_period_s / self.physics_dt_s
        if self.physics_dt_s <= 0.0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"physics_dt_s {self.physics_dt_s} must divide the control period {self.history.control_period_s}")
        if self.distances not in ("footprints", "drake"):
            raise ValueError(f"distances must be 'footprints' or 'drake', got {self.distances!r}")
        if self.n_rays < 1:
            raise ValueError(f"n_rays must be >= 1, got {self.n_rays}")

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.history.control_period_s / self.physics_dt_s))


@dataclass(frozen=True)
class StepRecord:
    """The world after one control step."""

    step: int
    """Control steps taken since reset (1 after the first step)."""
    t_s: float
    """Simulated time, s."""
    observation: Observation
    """Both parts of the observation at the new step."""
    u_applied: np.ndarray
    """(2,) command (a m/s^2, omega rad/s) actually applied, i.e. clipped to the robot's bounds."""
    x: np.ndarray
    """(4,) true robot state (px m, py m, psi rad, v m/s) in W."""
    p_WH: np.ndarray
    """(2,) true human position in W, m."""
    v_WH: np.ndarray
    """(2,) true human velocity in W, m/s."""
    d_static_m: float
    """Smallest robot-to-static surface distance over the physics steps of this control step, m (< 0: penetration)."""
    d_human_m: float
    """Smallest robot-to-human surface distance over the physics steps of this control step, m."""
    collision_static: bool
    """``d_static_m <= 0``."""
    collision_human: bool
    """``d_human_m <= 0``."""
    goal_distance_m: float
    """Robot centre to goal at the new step, m."""


def _trial_rng(trial: Trial, stream: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([trial.seed, trial.index, zlib.crc32(f"{trial.scene}/{stream}".encode())]))


class World:
    """A scene with a robot and a human, stepped at the control rate.

    Args:
        scene_or_name: a built-in scene name, a scene folder / scene.yaml path, or a (Scene, folder) pair.
        config: simulation settings.
    """

    def __init__(self, scene_or_name: str | Path | tuple[Scene, Path], config: WorldConfig = WorldConfig()) -> None:
        if isinstance(scene_or_name, tuple):
            self.scene, self.folder = scene_or_name[0], Path(scene_or_name[1])
        else:
            self.scene, self.folder = load_scene(scene_or_name)
        self.config = config
        self.camera = config.camera or self.scene.camera
        self.footprints = Footprints.from_scene(self.scene)
        self.occluders = Occluders.from_scene(self.scene)
        half_fov = 0.5 * np.deg2rad(self.camera.fov_x_deg)
        self.ray_bearings = np.linspace(-half_fov, half_fov, config.n_rays) if config.n_rays > 1 else np.zeros(1)
        """(N,) ray bearings relative to the heading, rad, counter-clockwise positive (right to left)."""
        self._fov_y = fov_y_from_x(np.deg2rad(self.camera.fov_x_deg), self.camera.width, self.camera.height)
        self._style = RenderStyle()
        self.drake = DrakeScene(self.scene, self.folder, robot_radius=config.limits.radius, human=HumanBody())
        self.trial: Trial | None = None
        self._render = config.render

    # -- episode -----------------------------------------------------------------------------------

    def reset(self, trial: Trial, *, render: bool = True) -> Observation:
        """Start ``trial``: robot at rest at ``trial.start``, the human at its route's start. Returns the first observation.

        ``render=False`` leaves this episode's frames black, unrendered, as ``WorldConfig.render = False``
        does for every episode (for an episode in which nothing reads them; ``episode.run_episode``
        decides). Nothing else about the episode changes.
        """
        if trial.scene != self.scene.name:
            raise ValueError(f"trial is for scene {trial.scene!r}, this world holds {self.scene.name!r}")
        dr = self.config.randomization
        style = sample_style(dr, _trial_rng(trial, "appearance"), self.scene.lighting.background) if dr.enabled else RenderStyle()
        if style != self._style:
            self.drake = DrakeScene(self.scene, self.folder, robot_radius=self.config.limits.radius, human=trial.human.body, style=style)
            self._style = style
        self.drake.set_human_body(trial.human.body)
        self._noise_rng = _trial_rng(trial, "camera_noise")
        self.trial = trial
        self.goal = np.asarray(trial.goal, float)
        self.x = np.array([*trial.start, 0.0], float)
        self.walker = HumanWalker(trial.human, self.footprints)
        self._body_shape = body_shape(trial.human.body)
        self.steps = 0
        self._render = self.config.render and render
        self._frames: dict[int, np.ndarray] = {}
        """Control step -> camera frame; only the last 2D + 1 are kept."""
        self._human_track: list[np.ndarray] = []
        self._views: list[HumanView] = []
        self._observe()
        return self._observation()

    def step(self, u_applied: np.ndarray) -> StepRecord:
        """Apply ``u_applied`` = (a m/s^2, omega rad/s) for one control step (clipped to the robot's bounds)."""
        if self.trial is None:
            raise RuntimeError("call reset(trial) before step()")
        cfg = self.config
        u = clip_command(u_applied, cfg.limits)
        d_static, d_human = np.inf, np.inf
        for _ in range(cfg.substeps):
            self.x = integrate(self.x, u, cfg.physics_dt_s, cfg.limits.v_max)
            self.x[2] = wrap_angle(self.x[2])
            stopped = cfg.human_avoids_stopped_robot and self.x[3] < STOPPED_SPEED_MPS
            self.walker.step(cfg.physics_dt_s, (self.x[:2].copy(), cfg.limits.radius) if stopped else None)
            ds, dh = self.robot_distances()
            d_static, d_human = min(d_static, ds), min(d_human, dh)
        self.steps += 1
        self._observe()
        human = self.walker.state
        return StepRecord(
            step=self.steps,
            t_s=self.steps * cfg.history.control_period_s,
            observation=self._observation(),
            u_applied=u,
            x=self.x.copy(),
            p_WH=human.p_WH.copy(),
            v_WH=human.v_WH,
            d_static_m=float(d_static),
            d_human_m=float(d_human),
            collision_static=bool(d_static <= 0.0),
            collision_human=bool(d_human <= 0.0),
            goal_distance_m=float(np.linalg.norm(self.x[:2] - self.goal)),
        )

    # -- pieces ------------------------------------------------------------------------------------

    def _sync_drake(self) -> None:
        self.drake.set_robot_pose(*self.x[:3])
        h = self.walker.state
        self.drake.set_human_pose(h.p_WH[0], h.p_WH[1], h.heading)

    def robot_distances(self) -> tuple[float, float]:
        """(robot-static, robot-human) surface distances now, m (negative: penetration depth)."""
        if self.config.distances == "drake":
            self._sync_drake()
            return self.drake.robot_distances()
        p = self.x[:2]
        r = self.config.limits.radius
        d_static = float(self.footprints.signed_distance(p[None, :])[0]) - r
        d_human = float(np.linalg.norm(p - self.walker.state.p_WH)) - r - self.trial.human.body.radius_m  # type: ignore[union-attr]
        return d_static, d_human

    def camera_pose(self) -> np.ndarray:
        """4x4 X_WC of the robot's camera now."""
        cam = self.camera
        return robot_camera_pose(*self.x[:3], cam.mount_forward_m, cam.mount_height_m, np.deg2rad(cam.pitch_deg))

    def render_frame(self) -> np.ndarray:
        """The robot camera's RGB frame now, uint8 (H, W, 3) (black when rendering is off for this episode)."""
        cam = self.camera
        if not self._render:
            return np.zeros((cam.height, cam.width, 3), np.uint8)
        frame = self.drake.render(self.camera_pose(), cam.width, cam.height, self._fov_y)
        std = self._noise_std
        if std > 0.0:
            frame = np.clip(frame + self._noise_rng.normal(0.0, std, frame.shape), 0, 255).astype(np.uint8)
        return frame

    @property
    def _noise_std(self) -> float:
        dr = self.config.randomization
        return dr.camera_noise_std if dr.enabled else 0.0

    def human_mask(self) -> np.ndarray:
        """bool (H, W): the pixels where the renderer draws the human in the robot camera's frame now (its label
        image; the truth ``human_view`` is measured against)."""
        cam = self.camera
        self._sync_drake()
        return self.drake.human_mask(self.camera_pose(), cam.width, cam.height, self._fov_y)

    def ray_ranges(self) -> np.ndarray:
        """(N,) distance from the robot centre to the nearest static surface per bearing, m (inf: no hit within far_m)."""
        return self.footprints.ray_ranges(self.x[:2], self.x[2] + self.ray_bearings, self.camera.far_m)

    def human_view(self) -> HumanView:
        """The human in the camera's frame now: visible (some point of its rendered body in the image, not occluded)
        and its image box, px (``visibility.human_view``, the one visibility rule)."""
        cam, human = self.camera, self.walker.state
        return human_view(self.camera_pose(), cam.width, cam.height, np.deg2rad(cam.fov_x_deg), cam.near_m, cam.far_m,
                          human.p_WH, human.heading, self._body_shape, self.occluders)

    def _observe(self) -> None:
        if self._render:
            self._sync_drake()
        self._frames[self.steps] = self.render_frame()
        self._frames.pop(self.steps - (HISTORY_LENGTH - 1) * self.config.history.stride_steps - 1, None)
        self._human_track.append(self.walker.state.p_WH.copy())
        self._views.append(self.human_view())
        self._rays = self.ray_ranges()

    def _observation(self) -> Observation:
        k = self.steps
        stride = self.config.history.stride_steps
        idx = [max(0, k - j * stride) for j in range(HISTORY_LENGTH - 1, -1, -1)]
        track_idx = [max(0, k - j * stride) for j in range(HISTORY_LENGTH, -1, -1)]
        period = self.config.history.control_period_s
        c, s = np.cos(self.x[2]), np.sin(self.x[2])
        d = self.goal - self.x[:2]
        robot = RobotObservation(
            frames=np.stack([self._frames[i] for i in idx]),
            speed=float(self.x[3]),
            goal_R=np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]]),
        )
        privileged = PrivilegedObservation(
            x=self.x.copy(),
            ray_bearings=self.ray_bearings.copy(),
            ray_ranges=self._rays,
            human_track=np.stack([self._human_track[i] for i in track_idx]),
            human_visible=np.array([self._views[i].visible for i in idx], bool),
            human_radius=float(self.trial.human.body.radius_m),  # type: ignore[union-attr]
            stride_s=self.config.history.stride_s,
            history_age_s=np.array([(k - i) * period for i in idx]),
            human_box_px=self._views[k].box_px.copy(),
        )
        return Observation(robot=robot, privileged=privileged)

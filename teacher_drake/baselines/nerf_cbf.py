"""NeRF-CBF-like baseline: sampled commands, depth rendered at each predicted state, a depth barrier.

The original (Tong et al., "Enforcing safety for vision-based controllers via control
barrier functions and neural radiance fields", 2023) renders, from a NeRF of the
scene, the depth image expected after each of a set of sampled actions, evaluates a
barrier on it (the nearest depth against a safety distance) with the discrete-time
CBF condition h(x_{t+1}) >= (1 - gamma) h(x_t), and executes the passing action
closest to the nominal one.

Here, each control step:

1. candidates: u_nom (clipped to the box) and ``candidates - 1`` draws
   u_nom + N(0, diag(sigma_a^2, sigma_omega^2)), clipped to the box; the draws come from a
   generator seeded by (``seed``, trial seed, trial index, scene), so a trial's
   candidates are the same in every run;
2. each candidate's state after one control period is predicted exactly
   (``robot.integrate``, the world's own integrator);
3. the depth image there is rendered from the exact obstacle prisms
   (``depth_render.DepthRenderer``, RenderEngineVtk, the robot camera's intrinsics and
   mount) with the human composited in by rendering its collision cylinder at its true
   position now (no velocity: the scene is treated as static);
4. the barrier is h = min over the image's pixels of the horizontal distance from the
   robot centre to the pixel's 3-D point, less (robot radius + ``margin_m``), capped at
   the camera's far range (nothing in view gives the cap);
5. the candidates are tried nearest to u_nom first (Euclidean in (a, omega)); the first
   with h(x_{t+1}) >= (1 - gamma) h(x_t) is sent (so the closest passing one). When none
   passes, the filter brakes fully, (a_min, 0).

Rendering stops at the first passing candidate, so a step costs two renders when u_nom
passes and ``candidates + 1`` when none does.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from teacher_drake.baselines.inputs import invalid_field
from teacher_drake.limits import RobotLimits
from teacher_drake.observation import Observation
from teacher_drake.world.robot import integrate
from teacher_drake.world.scene import CameraConfig, Scene
from teacher_drake.cbf.teacher import INTERVENE_TOL



@dataclass(frozen=True)
class NerfCBFConfig:
    """Sampling, barrier and prediction (SI units)."""

    candidates: int = 20
    """Commands tried per step: u_nom and ``candidates - 1`` Gaussian perturbations of it."""
    sigma_a: float = 0.5
    """Std of the acceleration perturbation, m/s^2."""
    sigma_omega: float = 0.5
    """Std of the yaw-rate perturbation, rad/s."""
    gamma: float = 0.2
    """Discrete-time CBF rate: h(x_{t+1}) >= (1 - gamma) h(x_t), in (0, 1]."""
    margin_m: float = 0.10
    """Safety distance beyond the robot radius, m: h = nearest horizontal distance - radius - margin."""
    control_period_s: float = 0.1
    """Prediction horizon: one control period, s."""
    seed: int = 0
    """Seeds the perturbations (with the trial's seed and index)."""
    limits: RobotLimits = field(default_factory=RobotLimits)

    def __post_init__(self) -> None:
        if self.candidates < 1:
            raise ValueError(f"NerfCBFConfig.candidates must be >= 1, got {self.candidates}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"NerfCBFConfig.gamma must lie in (0, 1], got {self.gamma}")
        for name in ("sigma_a", "sigma_omega", "margin_m"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"NerfCBFConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not self.control_period_s > 0.0:
            raise ValueError(f"NerfCBFConfig.control_period_s must be > 0, got {self.control_period_s}")


def sample_candidates(u_nom: np.ndarray, rng: np.random.Generator, config: NerfCBFConfig) -> np.ndarray:
    """(K, 2) candidates, nearest to u_nom first: u_nom clipped to the box, then the clipped perturbations."""
    noise = rng.normal(size=(config.candidates - 1, 2)) * np.array([config.sigma_a, config.sigma_omega])
    cands = np.clip(np.vstack([u_nom, u_nom + noise]), config.limits.u_min, config.limits.u_max)
    return cands[np.argsort(np.linalg.norm(cands - u_nom, axis=1), kind="stable")]


def trial_rng(seed: int, trial: Any) -> np.random.Generator:
    """The perturbations' generator for ``trial`` (a ``scenarios.Trial``): seeded by (seed, trial seed, index, scene)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(trial.seed), int(trial.index), zlib.crc32(trial.scene.encode())]))


def depth_barrier(depth: np.ndarray, rays_C: np.ndarray, X_WC: np.ndarray, p_W: np.ndarray, clearance_m: float, cap_m: float) -> float:
    """h = min over pixels of the horizontal distance from ``p_W`` (2,) to the pixel's point, less ``clearance_m``.

    Args:
        depth: (H, W) depth along +z_C, m (inf: nothing; 0: nearer than the near clip, taken at the camera).
        rays_C: (H, W, 3) pixel rays at unit depth (``DepthRenderer.pixel_rays_C``).
        X_WC: 4x4 camera pose in W.
        p_W: robot centre in W, m.
        clearance_m: robot radius plus safety margin, m.
        cap_m: the value when nothing is nearer (the camera's far range less ``clearance_m``), m.
    """
    hit = np.isfinite(depth)
    if not hit.any():
        return float(cap_m)
    p_C = depth[hit][:, None] * rays_C[hit]
    p_WQ = p_C @ X_WC[:2, :3].T + X_WC[:2, 3]
    nearest = float(np.min(np.linalg.norm(p_WQ - p_W, axis=1)))
    return min(nearest - clearance_m, float(cap_m))


@dataclass(frozen=True)
class NerfStep:
    """One filtering step."""

    u_safe: np.ndarray
    """(2,) command sent."""
    feasible: bool
    """Some candidate passed (False: braking)."""
    intervened: bool
    h_now: float
    """Barrier at the current state, m."""
    h_next: float
    """Barrier at the sent candidate's predicted state, m (NaN when braking)."""
    tried: int
    """Candidates rendered and tested this step."""
    reason: str = ""
    """'' | 'no candidate passes' | 'non-finite input: <field>'."""

    def info(self) -> dict[str, Any]:
        return {"intervened": self.intervened, "feasible": self.feasible, "fallback": bool(self.reason), "reason": self.reason,
                "min_h": self.h_now, "h_next": self.h_next, "tried": self.tried}


class NerfCBFFilter:
    """The NeRF-CBF-like baseline as a ``teacher_drake.policy.SafetyFilter`` (reads ``obs.privileged``).

    Args:
        scene: the scene whose obstacle prisms are rendered.
        camera: the robot camera (size, field of view, clipping, mount).
        config: sampling, barrier and limits.
    """

    name = "nerf-cbf"
    reads_frames = False

    def __init__(self, scene: Scene, camera: CameraConfig, config: NerfCBFConfig = NerfCBFConfig()) -> None:
        from teacher_drake.world.depth_render import DepthRenderer
        from teacher_drake.world.human_body import HumanBody

        self.config = config
        self.scene_name = scene.name
        self.renderer = DepthRenderer(scene, camera)
        self._rays_C = self.renderer.pixel_rays_C()
        self._clearance = config.limits.radius + config.margin_m
        self._cap = camera.far_m - self._clearance
        self._human_height = HumanBody().height_m
        self._rng = np.random.default_rng(config.seed)

    def reset(self, trial: Any) -> None:
        """Seed the perturbations from the trial and take the human's height from its body."""
        self._rng = trial_rng(self.config.seed, trial)
        self._human_height = float(trial.human.body.height_m)

    def barrier(self, x: np.ndarray) -> float:
        """h at robot state ``x`` (4,) with the human where ``set_human`` last put it, m."""
        X_WC = self.renderer.camera_pose(x)
        return depth_barrier(self.renderer.render(X_WC), self._rays_C, X_WC, np.asarray(x[:2], float), self._clearance, self._cap)

    def predict(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(4,) state after one control period under constant ``u`` (the world's exact integrator)."""
        return integrate(x, u, self.config.control_period_s, self.config.limits.v_max)

    def step(self, obs: Observation, u_nom: np.ndarray) -> NerfStep:
        """Filter one command. Wrong shapes raise ValueError; non-finite inputs brake fully (a_min, 0)."""
        cfg = self.config
        u_nom = np.asarray(u_nom, float)
        if u_nom.shape != (2,):
            raise ValueError(f"u_nom must have shape (2,), got {u_nom.shape}")
        priv = obs.privileged
        x = np.asarray(priv.x, float)
        p_WH = np.asarray(priv.human_track, float)[-1]
        brake = np.array([cfg.limits.a_min, 0.0])
        bad = invalid_field(u_nom, x, p_WH, float(priv.human_radius))
        if bad:
            return NerfStep(brake, False, True, np.nan, np.nan, 0, f"non-finite input: {bad}")
        cands = sample_candidates(u_nom, self._rng, cfg)
        self.renderer.set_human(p_WH, float(priv.human_radius), self._human_height)
        h_now = self.barrier(x)
        bound = (1.0 - cfg.gamma) * h_now
        for k, u in enumerate(cands):
            h_next = self.barrier(self.predict(x, u))
            if h_next >= bound:
                return NerfStep(u, True, bool(np.abs(u - u_nom).max() > INTERVENE_TOL), h_now, h_next, k + 1)
        return NerfStep(brake, False, True, h_now, np.nan, len(cands), "no candidate passes")

    def filter(self, obs: Observation, u_nom: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """(2,) safe command and info (``intervened``, ``feasible``, ``fallback``, ``reason``, ``min_h``, ``h_next``, ``tried``)."""
        step = self.step(obs, u_nom)
        return step.u_safe, step.info()


def for_world(world, **overrides) -> NerfCBFFilter:
    """The filter matched to ``world``: its scene, camera, robot limits and control period."""
    config = NerfCBFConfig(limits=world.config.limits, control_period_s=world.config.history.control_period_s, **overrides)
    return NerfCBFFilter(world.scene, world.camera, config)

"""Soft Actor-Critic nominal policy (stable-baselines3) on the world as a Gymnasium environment.

``NavigationEnv`` wraps ``teacher_drake.world.World`` (it passes
``gymnasium.utils.env_checker.check_env``):

- observation: Dict ``image`` uint8 (9, H, W) (the three-frame RGB history,
  ``base.frames_chw``) and ``state`` float32 (4,) (``base.state_features``:
  speed, log goal distance, goal bearing cos/sin, from odometry). Nothing
  privileged: the trained policy runs on ``obs.robot`` alone.
- action: unit box [-1, 1]^2 mapped affinely to (a m/s^2, omega rad/s).
- timing: the agent acts at 5 Hz; each command is held for ``hold_physics_steps``
  (4) physics steps of the world (20 Hz), i.e. for as many of the world's
  control steps as that spans.
- reward per agent step: ``success`` when reaching the goal, ``collision`` (< 0)
  on a static or human collision, ``-time_penalty`` always, plus the goal-progress
  shaping Phi(s') - Phi(s) with Phi = -``progress_gain`` * geodesic distance to the
  goal on the static map (m; ``planner.GoalField``), terminal states included.
  It is potential-based with an undiscounted potential: over an episode it sums to
  the progress made, Phi(s_T) - Phi(s_0). The discounted form gamma Phi(s') - Phi(s)
  with Phi = 0 at terminal states is not used on purpose: it pays (1 - gamma) d per
  step for standing still d metres from the goal and +d for colliding there, a
  trap a short SAC run falls into (it learned to stand still).
- episodes: the k-th episode after ``reset(seed=s)`` is
  ``scenarios.sample_trial(scene, trial_seed + s, k)``, so a seed fixes every
  episode, and ``trial_seed`` keeps training trials apart from evaluation seeds.
  Episodes end as the world's do (success, collision, 50 s timeout = truncation).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from teacher_drake.config import from_dict, to_dict
from teacher_drake.episode import step_outcome
from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.base import STATE_FEATURES, frames_chw, state_features
from teacher_drake.nominal.files import read_policy_file, save_policy_file
from teacher_drake.nominal.networks import ImageEncoder, unit_to_command
from teacher_drake.nominal.planner import GridMap, PlannerConfig
from teacher_drake.progress import progress

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RewardConfig:
    success: float = 10.0
    """Terminal reward for reaching the goal."""
    collision: float = -10.0
    """Terminal reward for a static or human collision."""
    time_penalty: float = 0.02
    """Subtracted every agent step (0.2 s)."""
    progress_gain: float = 1.0
    """Phi = -progress_gain * geodesic distance to the goal, per m."""


@dataclass(frozen=True)
class RLConfig:
    """SAC run. The defaults are the full budget (100k agent steps, about 2 h on two cores); tests pass a tiny one."""

    timesteps: int = 100_000
    """Agent steps (5 Hz) of training."""
    hold_physics_steps: int = 4
    """Physics steps each command is held (4 at 20 Hz = 5 Hz acting)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    gamma: float = 0.99
    """SAC discount."""
    buffer_size: int = 50_000
    """Replay buffer transitions (each holds two uint8 images: ~60 kB at 80 x 40)."""
    learning_starts: int = 1000
    batch_size: int = 64
    learning_rate: float = 3e-4
    train_freq: int = 1
    gradient_steps: int = 1
    width: int = 16
    """Channels of the CNN's wider layers (actor and each critic have their own CNN)."""
    features: int = 64
    """Image feature size."""
    net_arch: tuple[int, ...] = (128, 128)
    """Hidden layers of the actor and critic heads."""
    trial_seed: int = 8001
    """Seed of the training trials (evaluation uses its own seeds)."""
    seed: int = 0
    """Seed of SAC (networks, exploration, replay sampling)."""

    def __post_init__(self) -> None:
        if self.timesteps < 1 or self.hold_physics_steps < 1 or self.buffer_size < 1 or self.batch_size < 1:
            raise ValueError(f"RL budget must be positive: {self}")
        if not 0.0 < self.gamma <= 1.0 or self.learning_rate <= 0:
            raise ValueError(f"invalid RL optimisation settings: {self}")


STATE_LOW = np.array([0.0, 0.0, -1.0, -1.0], np.float32)
STATE_HIGH = np.array([1.0, 12.0, 1.0, 1.0], np.float32)
"""Bounds of ``base.state_features``: v / v_max, log(1 + d / 1 m) (up to ~160 km), cos, sin."""


def _spaces(image_shape: tuple[int, int]) -> tuple[gymnasium.spaces.Dict, gymnasium.spaces.Box]:
    """(observation space, action space) for camera frames of (H, W) px."""
    obs_space = gymnasium.spaces.Dict(
        {
            "image": gymnasium.spaces.Box(0, 255, (9, *image_shape), np.uint8),
            "state": gymnasium.spaces.Box(STATE_LOW, STATE_HIGH, (STATE_FEATURES,), np.float32),
        }
    )
    return obs_space, gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)


class NavigationEnv(gymnasium.Env):
    """Point-goal navigation in one scene, as seen by an RGB robot (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, scene: str, *, world_config=None, reward: RewardConfig = RewardConfig(), hold_physics_steps: int = 4, trial_seed: int = 0):
        from teacher_drake.world import World, WorldConfig

        self.world = World(scene, world_config if world_config is not None else WorldConfig())
        self.scene = scene
        self.reward_config = reward
        self.limits: RobotLimits = self.world.config.limits
        self.control_steps = _control_steps(self.world.config, hold_physics_steps)
        """World control steps per agent step."""
        self.image_shape = (self.world.camera.height, self.world.camera.width)
        """(H, W) of the camera frames, px."""
        self.observation_space, self.action_space = _spaces(self.image_shape)
        self._grid = GridMap(self.world.scene, self.limits.radius, PlannerConfig())
        self._trial_seed = trial_seed
        self._seed = 0
        self._index = 0
        self._field = None
        self._potential = 0.0

    def _observe(self, obs) -> dict[str, np.ndarray]:
        return {"image": frames_chw(obs.robot.frames), "state": state_features(obs.robot.speed, obs.robot.goal_R, self.limits)}

    def _phi(self, obs) -> float:
        return -self.reward_config.progress_gain * self._field.geodesic_distance(np.asarray(obs.privileged.x[:2]))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        from teacher_drake.scenarios import sample_trial

        super().reset(seed=seed)
        if seed is not None:
            self._seed, self._index = seed, 0
        trial = sample_trial(self.scene, self._trial_seed + self._seed, self._index)
        self._index += 1
        obs = self.world.reset(trial)
        self._field = self._grid.plan_to(np.asarray(trial.goal, dtype=float))
        self._potential = self._phi(obs)
        return self._observe(obs), {"trial_index": trial.index}

    def step(self, action):
        if self._field is None:
            raise RuntimeError("NavigationEnv.step called before reset")
        u = unit_to_command(np.asarray(action, dtype=float).reshape(2), self.limits)
        for _ in range(self.control_steps):
            record = self.world.step(u)
            outcome = step_outcome(record, self.world.config)
            if outcome is not None:
                break
        cfg = self.reward_config
        terminated = outcome in ("success", "S", "D")
        truncated = outcome == "TO"
        potential = self._phi(record.observation)
        reward = potential - self._potential - cfg.time_penalty
        reward += cfg.success if outcome == "success" else cfg.collision if outcome in ("S", "D") else 0.0
        self._potential = potential
        return self._observe(record.observation), float(reward), terminated, truncated, {"outcome": outcome}


def _control_steps(world_config, hold_physics_steps: int) -> int:
    """World control steps spanning ``hold_physics_steps`` physics steps; ValueError if they do not divide."""
    per_control = world_config.substeps
    if hold_physics_steps % per_control:
        raise ValueError(f"hold_physics_steps={hold_physics_steps} is not a multiple of the world's {per_control} physics steps per control step")
    return hold_physics_steps // per_control


class NavFeatures(BaseFeaturesExtractor):
    """Features extractor for the Dict space {'image': uint8 (9, H, W), 'state': float32 (4,)}.

    SB3 has already scaled the image to [0, 1] (``normalize_images=True``).
    """

    def __init__(self, observation_space: gymnasium.spaces.Dict, width: int = 32, features: int = 128):
        super().__init__(observation_space, features_dim=features + STATE_FEATURES)
        self.encoder = ImageEncoder(channels=observation_space["image"].shape[0], width=width, features=features)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([self.encoder(observations["image"]), observations["state"]], dim=1)


def _policy_kwargs(config: RLConfig) -> dict[str, Any]:
    return {
        "features_extractor_class": NavFeatures,
        "features_extractor_kwargs": {"width": config.width, "features": config.features},
        "net_arch": list(config.net_arch),
    }


class RLPolicy:
    """A trained SAC actor behind the nominal-policy interface (deterministic mean action).

    Acts every ``hold_steps`` control steps and holds the command in between (5 Hz at a 10 Hz world).
    Reads only ``obs.robot``.
    """

    name = "rl"

    def __init__(self, sac_policy, image_shape: tuple[int, int], hold_steps: int, limits: RobotLimits = RobotLimits()):
        self.sac_policy = sac_policy.eval()
        self.image_shape = tuple(image_shape)
        self.hold_steps = hold_steps
        self.limits = limits
        self._u = np.zeros(2)
        self._step = 0

    @classmethod
    def load(cls, path: str | Path, limits: RobotLimits = RobotLimits(), physics_steps_per_control: int = 2) -> RLPolicy:
        """Load a file written by ``train_rl``; ``physics_steps_per_control`` is the world's (for the hold)."""
        return cls.from_record(read_policy_file(path), str(path), limits, physics_steps_per_control)

    @classmethod
    def from_record(cls, record: dict, source: str, limits: RobotLimits = RobotLimits(), physics_steps_per_control: int = 2) -> RLPolicy:
        """Build from a ``files.read_policy_file`` record; ``source`` names it in errors."""
        from stable_baselines3.sac.policies import MultiInputPolicy

        if record["kind"] != "rl":
            raise ValueError(f"{source}: a {record['kind']!r} policy, not 'rl'")
        config = from_dict(RLConfig, record["config"], source=source)
        image_shape = tuple(record["image_shape"])
        obs_space, action_space = _spaces(image_shape)
        policy = MultiInputPolicy(obs_space, action_space, lambda _: config.learning_rate, **_policy_kwargs(config))
        policy.load_state_dict(record["weights"])
        hold = config.hold_physics_steps // physics_steps_per_control
        if hold < 1 or config.hold_physics_steps % physics_steps_per_control:
            raise ValueError(f"{source}: trained holding {config.hold_physics_steps} physics steps, not a multiple of {physics_steps_per_control}")
        return cls(policy, image_shape, hold, limits)

    def reset(self, trial) -> None:
        self._step = 0

    def act(self, obs) -> np.ndarray:
        if self._step % self.hold_steps == 0:
            image = frames_chw(obs.robot.frames)
            if image.shape[1:] != self.image_shape:
                raise ValueError(f"RL policy trained on {self.image_shape} frames, got {image.shape[1:]}")
            state = state_features(obs.robot.speed, obs.robot.goal_R, self.limits)
            with torch.no_grad():
                unit, _ = self.sac_policy.predict({"image": image, "state": state}, deterministic=True)
            self._u = unit_to_command(unit, self.limits)
        self._step += 1
        return self._u.copy()


class _ProgressCallback(BaseCallback):
    """Advances ``teacher_drake.progress`` once per agent step."""

    def __init__(self, total: int, quiet: bool):
        super().__init__()
        self._bar = iter(progress(range(total), desc="SAC training", quiet=quiet))

    def _on_step(self) -> bool:
        next(self._bar, None)
        return True

    def _on_training_end(self) -> None:
        for _ in self._bar:
            pass


def train_rl(scene: str, out: str | Path, config: RLConfig = RLConfig(), *, world_config=None, quiet: bool = False) -> Path:
    """Train SAC in ``scene`` (built-in name or scene path) for ``config.timesteps`` agent steps; save to ``out``."""
    from stable_baselines3 import SAC

    env = NavigationEnv(
        scene, world_config=world_config, reward=config.reward, hold_physics_steps=config.hold_physics_steps, trial_seed=config.trial_seed
    )
    model = SAC(
        "MultiInputPolicy",
        env,
        learning_rate=config.learning_rate,
        buffer_size=config.buffer_size,
        learning_starts=config.learning_starts,
        batch_size=config.batch_size,
        gamma=config.gamma,
        train_freq=config.train_freq,
        gradient_steps=config.gradient_steps,
        policy_kwargs=_policy_kwargs(config),
        seed=config.seed,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=config.timesteps, callback=_ProgressCallback(config.timesteps, quiet))
    _log.info("SAC: %d agent steps in %s", config.timesteps, scene)
    return save_policy_file(out, kind="rl", scene=str(scene), config=to_dict(config), image_shape=env.image_shape, weights=model.policy.state_dict())

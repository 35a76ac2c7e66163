"""Soft Actor-Critic nominal policy (stable-baselines3) on the world as a Gymnasium environment.

``NavigationEnv`` wraps ``teacher_drake.world.simulation.World`` (it passes
``gymnasium.utils.env_checker.check_env``):

- observation: Dict ``image`` uint8 (9, H, W) (the three-frame RGB history,
  ``base.frames_chw``) and ``state`` float32 (4,) (``base.state_features``:
  speed, log goal distance, goal bearing cos/sin, from odometry). Nothing
  privileged: the trained policy runs on ``obs.robot`` alone.
- action: unit box [-1, 1]^2. The first component is a speed reference
  v_ref = v_max (x0 + 1) / 2 in [0, v_max], turned into the acceleration that
  reaches it at the end of the hold, a = (v_ref - v) / T_hold clipped to
  [a_min, a_max]; the second is omega = omega_max x1 (``unit_to_speed_command``).
  So the centre of the box cruises at v_max / 2: uniform exploration drives
  around. (An affine map to a in [-2, 1] m/s^2 puts the centre at -0.5 m/s^2, and
  random actions then keep the robot at rest: SAC learned to stand still.)
- timing: the agent acts at 5 Hz; each command (a, omega) is held for
  ``hold_physics_steps`` (4) physics steps of the world (20 Hz, T_hold = 0.2 s),
  i.e. for as many of the world's control steps as that spans.
- reward per agent step: ``success`` when reaching the goal, ``collision`` (< 0)
  on a static or human collision, ``-time_penalty`` always, plus the goal-progress
  shaping Phi(s') - Phi(s) with Phi = -``progress_gain`` * geodesic distance to the
  goal on the static map (m; ``planner.GoalField``), terminal states included.
  It is potential-based with an undiscounted potential: over an episode it sums to
  the progress made, Phi(s_T) - Phi(s_0). The discounted form gamma Phi(s') - Phi(s)
  with Phi = 0 at terminal states is not used on purpose: it pays (1 - gamma) d per
  step for standing still d metres from the goal and +d for colliding there, a
  trap a short SAC run falls into (it learned to stand still).
- demonstrations: before SAC's own steps, ``demo_episodes`` expert episodes
  (``expert.ExpertPolicy``, acting at the same 5 Hz through the same action map)
  go into the replay buffer, as in SAC from demonstrations. The expert is
  privileged, but only its transitions are stored; the policy still sees
  nothing but the robot's observation. Without them, a random start rarely
  finds the goal within a budget that fits two cores.
- model selection: SAC's greedy policy is not monotone in training time (here it
  reached goals after 5k steps and stood still after 15k). Every
  ``validate_every`` steps the deterministic policy runs ``validation_episodes``
  fixed validation episodes (``reset(seed=VALIDATION_SEED_OFFSET)``, apart from
  training, demonstration and evaluation trials); the policy with the best
  (success rate, mean return) is what ``train_rl`` writes, as SB3's
  ``EvalCallback`` keeps its best model. The file's ``training`` entry holds the
  validation history and the step kept. Files hold the actor and its features
  extractor only (``actor_weights``), not the critics: all a deterministic policy needs.
- episodes: the k-th episode after ``reset(seed=s)`` is
  ``scenarios.sample_trial(scene, trial_seed + s, k)``, so a seed fixes every
  episode, and ``trial_seed`` keeps training trials apart from evaluation seeds.
  Episodes end as the world's do (success, collision, 50 s timeout = truncation).
"""

from __future__ import annotations

from teacher_drake.seeds import NOMINAL_TRAINING_BASE

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from teacher_drake.config import from_dict, to_dict
from teacher_drake.world.episode import step_outcome
from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.base import STATE_FEATURES, frames_chw, speed_tracking_accel, state_features
from teacher_drake.nominal.files import ACTOR_PREFIX, actor_weights, read_policy_file, save_policy_file
from teacher_drake.nominal.networks import ImageEncoder
from teacher_drake.nominal.planner import GridMap, PlannerConfig
from teacher_drake.progress import progress

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RewardConfig:
    success: float = 10.0
    """Terminal reward for reaching the goal."""
    collision: float = -10.0
    """Terminal reward for a static or human collision."""
    time_penalty: float = 0.05
    """Subtracted every agent step (0.2 s). Standing still until the 50 s limit then costs 12.5, more than a
    collision: at 0.02 (5 in all) SAC learned to stop or creep, since stopping never collides."""
    progress_gain: float = 1.0
    """Phi = -progress_gain * geodesic distance to the goal, per m."""


@dataclass(frozen=True)
class RLConfig:
    """SAC run. The defaults are the full budget (25k agent steps, see ``timesteps``); tests pass a tiny one."""

    timesteps: int = 25_000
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
    """Channels of the CNN's wider layers."""
    features: int = 64
    """Image feature size."""
    net_arch: tuple[int, ...] = (128, 128)
    """Hidden layers of the actor and critic heads."""
    share_features: bool = True
    """One CNN for actor and critics, trained by the critic loss (SB3 ``share_features_extractor``): a third less compute per gradient step."""
    demo_episodes: int = 40
    """Expert episodes put in the replay buffer before training (0 = none)."""
    validate_every: int = 2500
    """Agent steps between validations (0 = none: the final policy is kept)."""
    validation_episodes: int = 20
    """Fixed validation episodes per validation."""
    trial_seed: int = NOMINAL_TRAINING_BASE + 8001
    """Seed of the training trials (evaluation uses its own seeds); demonstrations use trial_seed + DEMO_SEED_OFFSET."""
    seed: int = 0
    """Seed of SAC (networks, exploration, replay sampling)."""

    def __post_init__(self) -> None:
        counts = (self.timesteps, self.hold_physics_steps, self.buffer_size, self.batch_size, self.validation_episodes)
        if min(counts) < 1 or self.demo_episodes < 0 or self.validate_every < 0:
            raise ValueError(f"RL budget must be positive: {self}")
        if not 0.0 < self.gamma <= 1.0 or self.learning_rate <= 0:
            raise ValueError(f"invalid RL optimisation settings: {self}")


DEMO_SEED_OFFSET = 1_000_000
"""Demonstration episodes are ``NavigationEnv`` episodes after ``reset(seed=DEMO_SEED_OFFSET)``: apart from SAC's own."""
VALIDATION_SEED_OFFSET = 2_000_000
"""Validation episodes are those after ``reset(seed=VALIDATION_SEED_OFFSET)``."""


def unit_to_speed_command(x: np.ndarray, speed: float, hold_s: float, limits: RobotLimits) -> np.ndarray:
    """Unit action (2,) -> command (a m/s^2, omega rad/s) for a robot at ``speed`` m/s, held ``hold_s`` s.

    x0 in [-1, 1] is the speed reference v_ref = v_max (x0 + 1) / 2; a = (v_ref - speed) / hold_s
    (clipped to [a_min, a_max]) reaches it at the end of the hold. x1 is omega / omega_max.
    """
    x = np.clip(np.asarray(x, dtype=float).reshape(2), -1.0, 1.0)
    v_ref = 0.5 * (x[0] + 1.0) * limits.v_max
    return np.array([speed_tracking_accel(v_ref, speed, hold_s, limits), x[1] * limits.omega_max])


def speed_command_to_unit(u: np.ndarray, speed: float, hold_s: float, limits: RobotLimits) -> np.ndarray:
    """Inverse of ``unit_to_speed_command``: the unit action whose held command best matches ``u``, float32 (2,).

    The speed reference is where ``u``'s acceleration takes the robot after ``hold_s``, clipped to [0, v_max].
    """
    u = np.asarray(u, dtype=float).reshape(2)
    v_ref = np.clip(speed + u[0] * hold_s, 0.0, limits.v_max)
    omega = np.clip(u[1], -limits.omega_max, limits.omega_max)
    return np.array([2.0 * v_ref / limits.v_max - 1.0, omega / limits.omega_max], np.float32)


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
        from teacher_drake.world.simulation import World, WorldConfig

        self.world = World(scene, world_config if world_config is not None else WorldConfig())
        self.scene = scene
        self.reward_config = reward
        self.limits: RobotLimits = self.world.config.limits
        self.control_steps, self.hold_s = _hold(self.world.config, hold_physics_steps)
        """World control steps per agent step, and the same hold in seconds."""
        self.image_shape = (self.world.camera.height, self.world.camera.width)
        """(H, W) of the camera frames, px."""
        self.observation_space, self.action_space = _spaces(self.image_shape)
        self._grid = GridMap(self.world.scene, self.limits.radius, PlannerConfig())
        self._trial_seed = trial_seed
        self._seed = 0
        self._index = 0
        self._field = None
        self._potential = 0.0
        self.trial = None
        """The current episode's ``scenarios.Trial``."""
        self.observation = None
        """The world's full ``Observation`` (privileged part included) after the last reset/step, for demonstrators."""

    def _observe(self, obs) -> dict[str, np.ndarray]:
        return {"image": frames_chw(obs.robot.frames), "state": state_features(obs.robot.speed, obs.robot.goal_R, self.limits)}

    def _phi(self, obs) -> float:
        return -self.reward_config.progress_gain * self._field.geodesic_distance(np.asarray(obs.privileged.x[:2]))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        from teacher_drake.world.scenarios import sample_trial

        super().reset(seed=seed)
        if seed is not None:
            self._seed, self._index = seed, 0
        trial = sample_trial(self.scene, self._trial_seed + self._seed, self._index)
        self._index += 1
        obs = self.world.reset(trial)
        self.trial, self.observation = trial, obs
        self._field = self._grid.plan_to(np.asarray(trial.goal, dtype=float))
        self._potential = self._phi(obs)
        return self._observe(obs), {"trial_index": trial.index}

    def step(self, action):
        if self._field is None:
            raise RuntimeError("NavigationEnv.step called before reset")
        u = unit_to_speed_command(action, self.observation.robot.speed, self.hold_s, self.limits)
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
        self.observation = record.observation
        return self._observe(record.observation), float(reward), terminated, truncated, {"outcome": outcome}


def _hold(world_config, hold_physics_steps: int) -> tuple[int, float]:
    """(world control steps, seconds) spanned by ``hold_physics_steps`` physics steps; ValueError if they do not divide."""
    per_control = world_config.substeps
    if hold_physics_steps % per_control:
        raise ValueError(f"hold_physics_steps={hold_physics_steps} is not a multiple of the world's {per_control} physics steps per control step")
    return hold_physics_steps // per_control, hold_physics_steps * world_config.physics_dt_s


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
        "share_features_extractor": config.share_features,
    }


class RLPolicy:
    """A trained SAC actor behind the nominal-policy interface (deterministic mean action).

    Acts every ``hold_steps`` control steps and holds the command in between (5 Hz at a 10 Hz world).
    Reads only ``obs.robot``.
    """

    name = "rl"

    def __init__(self, sac_policy, image_shape: tuple[int, int], hold_steps: int, hold_s: float, limits: RobotLimits = RobotLimits()):
        self.sac_policy = sac_policy.eval()
        self.image_shape = tuple(image_shape)
        self.hold_steps = hold_steps
        """Control steps each command is held."""
        self.hold_s = hold_s
        """The same hold in seconds (the speed reference is reached at its end)."""
        self.limits = limits
        self._u = np.zeros(2)
        self._step = 0

    @classmethod
    def load(cls, path: str | Path, world_config=None) -> RLPolicy:
        """Load a file written by ``train_rl`` for a world of ``world_config`` (default ``WorldConfig()``: limits and hold)."""
        return cls.from_record(read_policy_file(path), str(path), world_config)

    @classmethod
    def from_record(cls, record: dict, source: str, world_config=None) -> RLPolicy:
        """Build from a ``files.read_policy_file`` record; ``source`` names it in errors."""
        from stable_baselines3.sac.policies import MultiInputPolicy

        from teacher_drake.world.simulation import WorldConfig

        if record["kind"] != "rl":
            raise ValueError(f"{source}: a {record['kind']!r} policy, not 'rl'")
        config = from_dict(RLConfig, record["config"], source=source)
        world_config = world_config if world_config is not None else WorldConfig()
        try:
            hold_steps, hold_s = _hold(world_config, config.hold_physics_steps)
        except ValueError as err:
            raise ValueError(f"{source}: trained for another world: {err}") from None
        image_shape = tuple(record["image_shape"])
        obs_space, action_space = _spaces(image_shape)
        policy = MultiInputPolicy(obs_space, action_space, lambda _: config.learning_rate, **_policy_kwargs(config))
        actor = {key.removeprefix(ACTOR_PREFIX): value for key, value in actor_weights(record["weights"]).items()}
        try:
            policy.actor.load_state_dict(actor)
        except RuntimeError as err:  # missing, extra or misshapen tensors
            raise ValueError(f"{source}: its weights do not fit the SAC actor of its config ({str(err).splitlines()[0]})") from None
        return cls(policy, image_shape, hold_steps, hold_s, world_config.limits)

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
            self._u = unit_to_speed_command(unit, obs.robot.speed, self.hold_s, self.limits)
        self._step += 1
        return self._u.copy()


class _TrainingCallback(BaseCallback):
    """Advances ``teacher_drake.progress`` once per agent step; calls ``periodic(steps)`` every ``every`` steps (0 = never)."""

    def __init__(self, total: int, quiet: bool, every: int = 0, periodic=None):
        super().__init__()
        self._bar = iter(progress(range(total), desc="SAC training", quiet=quiet))
        self._every, self._periodic = every, periodic

    def _on_step(self) -> bool:
        next(self._bar, None)
        if self._every and self.num_timesteps % self._every == 0:
            self._periodic(self.num_timesteps)
        return True

    def _on_training_end(self) -> None:
        for _ in self._bar:
            pass


def validate(model, vec_env, episodes: int) -> dict[str, float]:
    """Success rate and mean return of ``model``'s deterministic policy on the fixed validation episodes.

    ``vec_env``: a one-env ``DummyVecEnv`` of ``NavigationEnv``; it is reseeded with
    ``VALIDATION_SEED_OFFSET`` so every call runs the same episodes (SB3 ``evaluate_policy``).
    """
    from stable_baselines3.common.evaluation import evaluate_policy

    outcomes: list[str] = []

    def record(local_vars: dict[str, Any], _globals: dict[str, Any]) -> None:
        if local_vars["done"]:
            outcomes.append(local_vars["info"]["outcome"])

    vec_env.seed(VALIDATION_SEED_OFFSET)
    returns, _ = evaluate_policy(model, vec_env, n_eval_episodes=episodes, deterministic=True, return_episode_rewards=True, callback=record, warn=False)
    return {"SR": sum(o == "success" for o in outcomes) / episodes, "return": float(np.mean(returns))}


def add_demonstrations(replay_buffer, env: NavigationEnv, episodes: int, *, quiet: bool = False) -> dict[str, int]:
    """Roll the privileged expert out for ``episodes`` episodes of ``env`` at the agent's 5 Hz; store every transition.

    The expert's command at each agent step becomes the unit action (``speed_command_to_unit``) that
    the environment then executes, so stored actions are exactly what produced the stored next
    observation. Episodes are those after ``env.reset(seed=DEMO_SEED_OFFSET)``. Time-limit ends are
    marked as truncations (``TimeLimit.truncated``), not terminals. Returns outcome counts.
    """
    from teacher_drake.nominal.expert import ExpertPolicy

    expert = ExpertPolicy(limits=env.limits, scene=env.world.scene)
    outcomes: dict[str, int] = {}
    for k in progress(range(episodes), desc="SAC demonstrations", quiet=quiet):
        obs, _ = env.reset(seed=DEMO_SEED_OFFSET if k == 0 else None)
        expert.reset(env.trial)
        while True:
            u = expert.act(env.observation)
            action = speed_command_to_unit(u, env.observation.robot.speed, env.hold_s, env.limits)
            next_obs, reward, terminated, truncated, info = env.step(action)
            replay_buffer.add(
                {key: value[None] for key, value in obs.items()},
                {key: value[None] for key, value in next_obs.items()},
                action[None],
                np.array([reward], np.float32),
                np.array([terminated or truncated]),
                [{"TimeLimit.truncated": truncated and not terminated}],
            )
            obs = next_obs
            if terminated or truncated:
                outcomes[info["outcome"]] = outcomes.get(info["outcome"], 0) + 1
                break
    return outcomes


def train_rl(
    scene: str, out: str | Path, config: RLConfig = RLConfig(), *, world_config=None, checkpoint_every: int = 0, quiet: bool = False
) -> Path:
    """Train SAC in ``scene`` (built-in name or scene path) for ``config.timesteps`` agent steps; save to ``out``.

    What is saved is the best validated policy (module docstring), or the final one when
    ``config.validate_every`` is 0 or no validation point is reached. With ``checkpoint_every``
    > 0, the policy of that moment is also saved every that many agent steps, next to ``out``
    as ``<stem>-<steps>.pt`` (same format, loadable by path).
    """
    import copy

    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    if checkpoint_every < 0:
        raise ValueError(f"checkpoint_every must be >= 0, got {checkpoint_every}")

    def make_env() -> NavigationEnv:
        return NavigationEnv(
            scene, world_config=world_config, reward=config.reward, hold_physics_steps=config.hold_physics_steps, trial_seed=config.trial_seed
        )

    env = make_env()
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
    if config.demo_episodes:
        outcomes = add_demonstrations(model.replay_buffer, env, config.demo_episodes, quiet=quiet)
        _log.info("SAC: %d demonstration transitions, outcomes %s", model.replay_buffer.size(), outcomes)
    out = Path(out)
    validation_env = DummyVecEnv([make_env]) if config.validate_every else None
    history: list[dict[str, float]] = []
    best: dict[str, Any] = {}

    def save(path: Path, weights: dict, training: dict[str, Any]) -> Path:
        return save_policy_file(
            path, kind="rl", scene=str(scene), config=to_dict(config), image_shape=env.image_shape, weights=actor_weights(weights), training=training
        )

    def periodic(steps: int) -> None:
        if checkpoint_every and steps % checkpoint_every == 0:
            path = save(out.with_name(f"{out.stem}-{steps}{out.suffix}"), model.policy.state_dict(), {"step": steps})
            _log.info("SAC: checkpoint after %d agent steps: %s", steps, path)
        if config.validate_every and steps % config.validate_every == 0:
            score = {"step": steps, **validate(model, validation_env, config.validation_episodes)}
            history.append(score)
            if not best or (score["SR"], score["return"]) > (best["SR"], best["return"]):
                best.update(score, weights=copy.deepcopy(actor_weights(model.policy.state_dict())))
            _log.info("SAC: validation after %d steps: SR %.2f, return %.2f (best: step %d)", steps, score["SR"], score["return"], best["step"])

    every = math.gcd(checkpoint_every, config.validate_every)
    model.learn(total_timesteps=config.timesteps, callback=_TrainingCallback(config.timesteps, quiet, every, periodic))
    _log.info("SAC: %d agent steps in %s", config.timesteps, scene)
    if not best:
        return save(out, model.policy.state_dict(), {"step": config.timesteps, "validation": history})
    kept = {k: v for k, v in best.items() if k != "weights"}
    _log.info("SAC: keeping the policy of step %d (validation SR %.2f, return %.2f)", kept["step"], kept["SR"], kept["return"])
    return save(out, best["weights"], {**kept, "validation": history})

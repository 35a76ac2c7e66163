"""RGB behaviour cloning of the privileged expert, with DAgger-style aggregation.

The learner sees what a robot has (``obs.robot``): the three-frame RGB
history, its speed and the goal in the robot frame from odometry; it outputs
(a m/s^2, omega rad/s) through the unit box (``networks.unit_to_command``).

Training (``train_il``), all in the target scene:

1. Roll out the expert on ``expert_episodes`` trials, recording every
   observation with the expert's command as its label.
2. For each of ``dagger_iterations`` rounds: roll out on ``dagger_episodes`` new
   trials, executing the expert's command with probability beta_i =
   ``beta_decay`` ** (i + 1) and the learner's otherwise (per step), label every
   visited observation with the expert's command, add them to the data set and
   train again. The learner thus sees the states its own mistakes lead to.

Each training round runs ``epochs`` passes of Adam on the mean squared error
of unit actions over the aggregated data. Trials are sampled with
``trial_seed``, kept apart from evaluation seeds.
"""

from __future__ import annotations

from teacher_drake.seeds import NOMINAL_TRAINING_BASE

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from teacher_drake.config import from_dict, to_dict
from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.base import frames_chw, state_features
from teacher_drake.nominal.expert import ExpertPolicy
from teacher_drake.nominal.files import read_policy_file, save_policy_file
from teacher_drake.nominal.networks import BCNet, command_to_unit, unit_to_command
from teacher_drake.progress import progress

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ILConfig:
    """Behaviour-cloning run. The defaults are the full budget (48 episodes, about 3 min on two cores); tests pass a tiny one."""

    expert_episodes: int = 24
    """Expert rollouts before the first training round."""
    dagger_iterations: int = 2
    """DAgger rounds after the first training round (0 = plain behaviour cloning)."""
    dagger_episodes: int = 12
    """Rollouts per DAgger round."""
    beta_decay: float = 0.5
    """Probability of executing the expert in DAgger round i (0-based) is beta_decay ** (i + 1)."""
    epochs: int = 8
    """Passes over the aggregated data per training round."""
    batch_size: int = 64
    learning_rate: float = 1e-3
    width: int = 32
    """Channels of the CNN's wider layers."""
    features: int = 128
    """Image feature size."""
    trial_seed: int = NOMINAL_TRAINING_BASE + 7001
    """Seed of the training trials (evaluation uses its own seeds)."""
    seed: int = 0
    """Seed of the network initialisation, batching and DAgger mixing."""

    def __post_init__(self) -> None:
        if self.expert_episodes < 1 or self.dagger_iterations < 0 or self.dagger_episodes < 1 or self.epochs < 1:
            raise ValueError(f"IL budget must be positive: {self}")
        if not 0.0 <= self.beta_decay <= 1.0 or self.batch_size < 1 or self.learning_rate <= 0:
            raise ValueError(f"invalid IL optimisation settings: {self}")


class ILPolicy:
    """A trained behaviour-cloning network behind the nominal-policy interface. Reads only ``obs.robot``."""

    name = "il"

    def __init__(self, net: BCNet, image_shape: tuple[int, int], limits: RobotLimits = RobotLimits()):
        self.net = net.eval()
        self.image_shape = tuple(image_shape)
        """(H, W) of the frames it was trained on, px."""
        self.limits = limits

    @classmethod
    def load(cls, path: str | Path, limits: RobotLimits = RobotLimits()) -> ILPolicy:
        """Load a file written by ``train_il``."""
        return cls.from_record(read_policy_file(path), str(path), limits)

    @classmethod
    def from_record(cls, record: dict, source: str, limits: RobotLimits = RobotLimits()) -> ILPolicy:
        """Build from a ``files.read_policy_file`` record; ``source`` names it in errors."""
        if record["kind"] != "il":
            raise ValueError(f"{source}: a {record['kind']!r} policy, not 'il'")
        config = from_dict(ILConfig, record["config"], source=source)
        net = BCNet(width=config.width, features=config.features)
        net.load_state_dict(record["weights"])
        return cls(net, tuple(record["image_shape"]), limits)

    def reset(self, trial) -> None:
        """Stateless between steps: the frame history comes with the observation."""

    def act(self, obs) -> np.ndarray:
        """(2,) command for one observation: the network's forward as plain tensor calls (``_forward``)."""
        image, state = self._inputs(obs)
        with torch.inference_mode():
            unit = self._forward(torch.from_numpy(image)[None], torch.from_numpy(state)[None])[0].numpy()
        return unit_to_command(unit, self.limits)

    def act_reference(self, obs) -> np.ndarray:
        """``act`` through ``BCNet``'s modules: the clear version ``act`` is tested against (the same command bit for bit)."""
        image, state = self._inputs(obs)
        with torch.no_grad():
            unit = self.net(torch.from_numpy(image)[None], torch.from_numpy(state)[None])[0].numpy()
        return unit_to_command(unit, self.limits)

    def _inputs(self, obs) -> tuple[np.ndarray, np.ndarray]:
        image = frames_chw(obs.robot.frames)
        if image.shape[1:] != self.image_shape:
            raise ValueError(f"IL policy trained on {self.image_shape} frames, got {image.shape[1:]}")
        return image, state_features(obs.robot.speed, obs.robot.goal_R, self.limits)

    def _forward(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """``BCNet.forward`` as the same torch kernels called directly: a batch of one pays ~13 module calls
        (hooks, dispatch) otherwise, per control step."""
        enc, head = self.net.encoder.net, self.net.head
        x = image.float() / 255.0
        for conv in (enc[0], enc[2], enc[4]):
            x = torch.relu(F.conv2d(x, conv.weight, conv.bias, conv.stride, conv.padding, conv.dilation, conv.groups))
        x = F.adaptive_avg_pool2d(x, enc[6].output_size).flatten(1)
        x = torch.relu(F.linear(x, enc[8].weight, enc[8].bias))
        x = torch.relu(F.linear(torch.cat([x, state], dim=1), head[0].weight, head[0].bias))
        return torch.tanh(F.linear(x, head[2].weight, head[2].bias))


class _Dataset:
    """Aggregated (image uint8 (9, H, W), state (4,), unit label (2,)) samples."""

    def __init__(self) -> None:
        self.images: list[np.ndarray] = []
        self.states: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.labels)

    def add(self, obs, u_expert: np.ndarray, limits: RobotLimits) -> None:
        self.images.append(frames_chw(obs.robot.frames))
        self.states.append(state_features(obs.robot.speed, obs.robot.goal_R, limits))
        self.labels.append(command_to_unit(u_expert, limits))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The samples stacked: images uint8 (N, 9, H, W), states float32 (N, 4), unit labels float32 (N, 2)."""
        return np.stack(self.images), np.stack(self.states), np.stack(self.labels)


class _Labeller:
    """Nominal policy used during collection: records the expert's label, executes expert or learner.

    Per step the expert's command is executed with probability ``beta``, else the learner's.
    """

    name = "il-collector"

    def __init__(self, expert: ExpertPolicy, learner: ILPolicy | None, beta: float, data: _Dataset, rng: np.random.Generator, limits: RobotLimits):
        self.expert, self.learner, self.beta = expert, learner, beta
        self.data, self.rng, self.limits = data, rng, limits

    def reset(self, trial) -> None:
        self.expert.reset(trial)

    def act(self, obs) -> np.ndarray:
        u_expert = self.expert.act(obs)
        self.data.add(obs, u_expert, self.limits)
        if self.learner is None or self.rng.random() < self.beta:
            return u_expert
        return self.learner.act(obs)


def _fit(net: BCNet, optimiser: torch.optim.Optimizer, data: _Dataset, config: ILConfig, rng: np.random.Generator, quiet: bool, desc: str) -> float:
    """``config.epochs`` passes of MSE on unit actions in shuffled batches; returns the last epoch's mean loss."""
    images, states, labels = (torch.from_numpy(a) for a in data.arrays())
    net.train()
    loss_sum = 0.0
    for _ in progress(range(config.epochs), desc=desc, quiet=quiet):
        loss_sum = 0.0
        order = torch.from_numpy(rng.permutation(len(labels)))
        for idx in order.split(config.batch_size):
            loss = torch.nn.functional.mse_loss(net(images[idx], states[idx]), labels[idx])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            loss_sum += loss.item() * len(idx)
        loss_sum /= len(labels)
    net.eval()
    return loss_sum


def train_il(scene: str, out: str | Path, config: ILConfig = ILConfig(), *, world_config=None, quiet: bool = False) -> Path:
    """Train an IL policy in ``scene`` (built-in name or scene path) and save it to ``out``; returns the path."""
    from teacher_drake.world.episode import run_episode
    from teacher_drake.world.scenarios import sample_trials
    from teacher_drake.world.simulation import World, WorldConfig

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    world = World(scene, world_config if world_config is not None else WorldConfig())
    limits = world.config.limits
    expert = ExpertPolicy(limits=limits, scene=world.scene)
    n_trials = config.expert_episodes + config.dagger_iterations * config.dagger_episodes
    trials = sample_trials(scene, config.trial_seed, n_trials)
    net = BCNet(width=config.width, features=config.features)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
    data = _Dataset()

    collector = _Labeller(expert, None, 1.0, data, rng, limits)
    for trial in progress(trials[: config.expert_episodes], desc="IL expert rollouts", quiet=quiet):
        run_episode(world, trial, collector)
    image_shape = data.images[0].shape[1:]
    loss = _fit(net, optimiser, data, config, rng, quiet, "IL training")
    _log.info("IL: %d expert samples, loss %.4f", len(data), loss)
    learner = ILPolicy(net, image_shape, limits)
    for i in range(config.dagger_iterations):
        collector = _Labeller(expert, learner, config.beta_decay ** (i + 1), data, rng, limits)
        start = config.expert_episodes + i * config.dagger_episodes
        for trial in progress(trials[start : start + config.dagger_episodes], desc=f"DAgger round {i + 1}", quiet=quiet):
            run_episode(world, trial, collector)
        loss = _fit(net, optimiser, data, config, rng, quiet, f"IL training round {i + 1}")
        _log.info("IL DAgger round %d: %d samples, loss %.4f", i + 1, len(data), loss)
    return save_policy_file(out, kind="il", scene=str(scene), config=to_dict(config), image_shape=image_shape, weights=net.state_dict())

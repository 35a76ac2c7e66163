"""Shared fixtures of the nominal-policy and evaluation tests: a built-in scene's world and tiny trained policies."""

import warnings

import pytest
import torch

from teacher_drake.nominal.il import ILConfig, train_il
from teacher_drake.nominal.rl import RLConfig, train_rl
from teacher_drake.world.simulation import World, WorldConfig

SCENE = "lobby"
"""The built-in scene the closed-loop tests run in."""
TINY_IL = ILConfig(expert_episodes=2, dagger_iterations=0, epochs=1, width=8, features=16, batch_size=32)
TINY_RL = RLConfig(timesteps=24, learning_starts=12, batch_size=8, buffer_size=256, width=8, features=16, net_arch=(32,), demo_episodes=1, validate_every=12, validation_episodes=1)


@pytest.fixture(scope="session")
def lobby_world():
    return World(SCENE, WorldConfig())


@pytest.fixture(scope="session")
def tiny_il_file(tmp_path_factory):
    """An IL policy trained on two short expert episodes: not good, but a real file of the real format."""
    return train_il(SCENE, tmp_path_factory.mktemp("il") / "il.pt", TINY_IL, world_config=WorldConfig(time_limit_s=5.0), quiet=True)


@pytest.fixture(scope="session")
def tiny_rl_file(tmp_path_factory):
    """A SAC policy after one demonstration episode and 24 agent steps (12 gradient steps), validated at steps 12 and 24."""
    return train_rl(SCENE, tmp_path_factory.mktemp("rl") / "rl.pt", TINY_RL, quiet=True)


class TinyVint(torch.nn.Module):
    """The ViNT contract: (obs_images [1, 18, 64, 85], goal [1, 3, 64, 85]) -> (dist [1, 1], waypoints [1, 5, 4])."""

    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.obs = torch.nn.Conv2d(18, 4, 5, stride=4)
        self.goal = torch.nn.Conv2d(3, 4, 5, stride=4)
        self.head = torch.nn.Linear(8, 21)

    def forward(self, obs_images: torch.Tensor, goal_image: torch.Tensor):
        f = torch.cat([self.obs(obs_images).mean(dim=(2, 3)), self.goal(goal_image).mean(dim=(2, 3))], dim=1)
        out = self.head(f)
        return out[:, :1], out[:, 1:].reshape(-1, 5, 4)


@pytest.fixture
def tiny_vint_model():
    return TinyVint().eval()


@pytest.fixture(scope="session")
def tiny_vint_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("vint") / "vint.ts"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch marks TorchScript deprecated
        torch.jit.script(TinyVint().eval()).save(str(path))
    return path

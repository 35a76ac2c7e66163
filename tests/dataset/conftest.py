"""Shared fixtures of the dataset tests: a tiny collected dataset, and synthetic stores without the world."""

import numpy as np
import pytest

from teacher_drake.config import to_dict
from teacher_drake.dataset.collect import CollectConfig, collect
from teacher_drake.dataset.store import EpisodeData
from teacher_drake.cbf.teacher import TeacherConfig
from teacher_drake.world.simulation import WorldConfig

TINY = CollectConfig(scene="lobby", nominals=("expert", "forward"), episodes=1, seed=3, world=WorldConfig(time_limit_s=2.5))
"""Four 25-step episodes: expert and forward, each as a nominal and a teacher rollout."""


@pytest.fixture(scope="session")
def tiny_config():
    return TINY


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    folder = tmp_path_factory.mktemp("data") / "tiny"
    report = collect(TINY, folder, quiet=True)
    return folder, report


# -- synthetic stores (no world): valid values the teacher accepts ------------------------------------

H, W, N_RAYS = 4, 6, 5


def _meta(**config):
    bearings = np.linspace(-0.9, 0.9, N_RAYS)
    return {
        "package_version": "test",
        "config": {
            "collect": {"scene": "lobby", "nominals": ["expert", "forward"], "rollouts": ["nominal", "teacher"], "episodes": 2, "seed": 0, **config},
            "teacher": to_dict(TeacherConfig(n_rays=N_RAYS, fov_rad=1.8)),
        },
        "image_height": H, "image_width": W, "history_stride": 2, "control_period_s": 0.1,
        "a_min": -2.0, "a_max": 1.0, "omega_max": 1.5, "v_max": 1.0, "fov_deg": 110.0, "n_rays": N_RAYS,
        "ray_bearings": bearings.tolist(), "nominals": ["expert", "forward"], "rollouts": ["nominal", "teacher"],
        "outcomes": ["success", "S", "D", "TO"],
    }


def _episode(rng, n, nominal=0, rollout=0, index=0, stride=2):
    """A valid synthetic episode: frames numbered by step so a history can be checked by value."""
    k = np.arange(n)
    feasible = rng.random(n) > 0.2
    u_safe = rng.uniform(-1, 1, (n, 2))
    u_safe[~feasible] = np.nan
    steps = {
        "frames": (np.arange(n)[:, None, None, None] + 10 * index + np.zeros((1, H, W, 3))).astype(np.uint8),
        "history": np.stack([np.maximum(0, k - 2 * stride), np.maximum(0, k - stride), k], axis=1),
        "speed": rng.uniform(0, 1, n),
        "u_nom": rng.uniform(-1, 1, (n, 2)),
        "u_safe": u_safe,
        "u_exec": rng.uniform(-1, 1, (n, 2)),
        "feasible": feasible,
        "intervened": rng.random(n) > 0.5,
        "visible": rng.random(n) > 0.5,
        "x": np.c_[rng.uniform(-3, 3, (n, 2)), rng.uniform(-3, 3, n), rng.uniform(0, 1, n)],
        "ray_ranges": np.where(rng.random((n, N_RAYS)) > 0.3, rng.uniform(0.3, 5, (n, N_RAYS)), np.inf),
        "human_track": rng.uniform(-3, 3, (n, 1, 4, 2)),
        "human_visible": rng.random((n, 1, 3)) > 0.5,
        "human_radius": np.full((n, 1), 0.25),
        "human_box": rng.uniform(0.0, 40.0, (n, 1, 4)).astype(np.float32),
    }
    return EpisodeData(steps, nominal, rollout, 1_000_000, index, 3)


@pytest.fixture(scope="session")
def make_meta():
    """meta(**collect overrides) -> a dataset.json dict for H x W frames and N_RAYS rays."""
    return _meta


@pytest.fixture(scope="session")
def make_episode():
    """episode(rng, n, nominal=0, rollout=0, index=0, stride=2) -> a valid synthetic ``EpisodeData``."""
    return _episode

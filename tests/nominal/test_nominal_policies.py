"""Every nominal policy runs a full episode in a built-in scene through the one registry interface."""

import numpy as np
import pytest
import torch

from teacher_drake.world.episode import OUTCOMES, run_episode
from teacher_drake.nominal.files import save_policy_file
from teacher_drake.nominal.registry import load_nominal
from teacher_drake.nominal.vint import SceneGoalRenderer, goal_pose
from teacher_drake.policy import NominalPolicy
from teacher_drake.world.scenarios import sample_trial

SCENE = "lobby"  # the built-in scene of the conftest fixtures


@pytest.mark.parametrize("kind", ["expert", "forward", "random", "il", "rl", "vint"])
def test_nominal_every_policy_runs_a_full_episode_in_a_builtin_scene(kind, lobby_world, tiny_il_file, tiny_rl_file, tiny_vint_file):
    spec = {"il": str(tiny_il_file), "rl": str(tiny_rl_file), "vint": f"vint:{tiny_vint_file}"}.get(kind, kind)
    policy = load_nominal(spec, lobby_world)
    assert isinstance(policy, NominalPolicy) and policy.name == kind
    trial = sample_trial(SCENE, 11, 1)
    result = run_episode(lobby_world, trial, policy)
    limits = lobby_world.config.limits
    assert result.outcome in OUTCOMES
    steps = len(result.u_nom)
    assert steps >= 1 and result.path.shape == (steps + 1, 4)
    # The episode ran to its end: an outcome other than a timeout ends it early, a timeout at the limit.
    assert (result.outcome == "TO") == (steps == round(lobby_world.config.time_limit_s / 0.1))
    assert np.all(np.isfinite(result.u_nom))
    assert np.all(result.u_nom[:, 0] >= limits.a_min) and np.all(result.u_nom[:, 0] <= limits.a_max)
    assert np.all(np.abs(result.u_nom[:, 1]) <= limits.omega_max)


def test_nominal_expert_reaches_goals_in_the_builtin_scene_without_static_collisions(lobby_world):
    """The expert ignores the human, but the static map never defeats it."""
    expert = load_nominal("expert", lobby_world)
    outcomes = [run_episode(lobby_world, sample_trial(SCENE, 3, i), expert).outcome for i in range(4)]
    assert "S" not in outcomes and "TO" not in outcomes
    assert "success" in outcomes


def test_nominal_registry_rejects_unknown_names_and_foreign_files(tmp_path, monkeypatch, lobby_world):
    monkeypatch.chdir(tmp_path)  # no runs/nominal/il-lobby.pt here (the shipped one serves 'il': tests/nominal/test_pretrained.py)
    with pytest.raises(ValueError, match="unknown nominal policy 'walk'"):
        load_nominal("walk", lobby_world)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"junk")
    with pytest.raises(ValueError, match="not a trained nominal policy file"):
        load_nominal(str(junk), lobby_world)
    with pytest.raises(ValueError, match="unknown trained policy kind"):
        save_policy_file(tmp_path / "x.pt", kind="ppo", scene=SCENE, config={}, image_shape=(40, 80), weights={})


def test_nominal_registry_resolves_a_bare_name_to_the_default_file(tmp_path, monkeypatch, lobby_world, tiny_il_file):
    monkeypatch.chdir(tmp_path)
    target = tmp_path / "runs" / "nominal" / f"il-{SCENE}.pt"
    target.parent.mkdir(parents=True)
    target.write_bytes(tiny_il_file.read_bytes())
    assert load_nominal("il", lobby_world).name == "il"


def test_nominal_vint_goal_image_is_the_scene_seen_from_the_goal(lobby_world):
    trial = sample_trial(SCENE, 0, 0)
    renderer = SceneGoalRenderer(lobby_world.scene, lobby_world.folder, lobby_world.camera)
    image = renderer(trial, goal_pose(trial))
    assert image.shape == (lobby_world.camera.height, lobby_world.camera.width, 3) and image.dtype == np.uint8
    assert image.std() > 5.0  # textured geometry, not a blank frame
    other = renderer(trial, goal_pose(trial) + np.array([0.0, 0.0, np.pi]))
    assert np.abs(other.astype(int) - image.astype(int)).mean() > 5.0  # looking the other way differs


def test_nominal_format_1_files_load_as_il_and_are_refused_as_rl(tmp_path, tiny_il_file, tiny_rl_file, lobby_world):
    """Format 1 had no ``training`` entry and RL actions that meant accelerations: IL still loads, RL must not."""
    from teacher_drake.nominal.files import FORMAT, read_policy_file

    for source, name in ((tiny_il_file, "il.pt"), (tiny_rl_file, "rl.pt")):
        record = torch.load(source, weights_only=True)
        record["format"] = "dcbf-nominal-1"
        del record["training"]
        torch.save(record, tmp_path / name)
    il = read_policy_file(tmp_path / "il.pt")
    assert il["format"] == FORMAT and il["training"] == {}
    load_nominal(str(tmp_path / "il.pt"), lobby_world)
    with pytest.raises(ValueError, match="retrain it: dcbf train-nominal rl"):
        load_nominal(str(tmp_path / "rl.pt"), lobby_world)

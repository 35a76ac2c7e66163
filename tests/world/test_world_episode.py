"""Episodes: outcomes, per-step logs, metrics, video and the live view."""

from __future__ import annotations

import dataclasses

import imageio.v2 as imageio
import numpy as np
import pytest

from teacher_drake.world.episode import EpisodeResult, episode_metrics, run_episode
from teacher_drake.world.human import HumanBehavior
from teacher_drake.policy import NominalPolicy, SafetyFilter
from teacher_drake.world.scenarios import Trial
from teacher_drake.world.scene import Obstacle, Scene
from teacher_drake.world.video import write_episode_video
from teacher_drake.world.simulation import World, WorldConfig

SCENE = Scene(
    name="yard",
    boundary=((-6.0, -4.0), (6.0, -4.0), (6.0, 4.0), (-6.0, 4.0)),
    obstacles=(Obstacle("wall", "box", 1.5, center=(5.0, 0.0), size=(0.3, 8.0), color=(0.6, 0.3, 0.2)),),
)
PARKED = HumanBehavior(kind="crossing", waypoints=((-5.0, 3.5),), start_delay_s=0.0, speed_mps=1.0)


class GoToGoal:
    """Turn towards the goal and drive at up to 0.8 m/s."""

    name = "go_to_goal"

    def reset(self, trial):
        pass

    def act(self, obs):
        g = obs.robot.goal_R
        return np.array([1.0 if obs.robot.speed < 0.8 else 0.0, 2.0 * np.arctan2(g[1], g[0])])


class Brake:
    """A 'filter' that always brakes (intervenes whenever the nominal command is not already braking)."""

    name = "brake"

    def reset(self, trial):
        pass

    def filter(self, obs, u_nom):
        return np.array([-2.0, 0.0]), {"intervened": bool(u_nom[0] > -2.0), "feasible": True}


def _trial(goal, human=PARKED, start=(-3.0, 0.0, 0.0)) -> Trial:
    return Trial(scene="yard", seed=0, index=0, start=start, goal=goal, human=human)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return World((SCENE, tmp_path_factory.mktemp("yard")), WorldConfig(render=False, time_limit_s=12.0))


def test_protocols_are_met():
    assert isinstance(GoToGoal(), NominalPolicy) and isinstance(Brake(), SafetyFilter)


def test_success_S_D_and_timeout(world):
    ok = run_episode(world, _trial((1.0, 2.0)), GoToGoal(), record=True)
    assert ok.outcome == "success" and 4.0 < ok.time_s < 12.0
    assert np.linalg.norm(ok.path[-1, :2] - [1.0, 2.0]) <= 1.0
    assert len(ok.records) == len(ok.u_nom) == len(ok.path) - 1 and ok.filter == "none"
    assert ok.min_distance_m == pytest.approx(min(min(r.d_static_m, r.d_human_m) for r in ok.records))

    assert run_episode(world, _trial((5.8, 0.0)), GoToGoal()).outcome == "S"  # goal behind the wall

    walker = HumanBehavior(kind="head_on", waypoints=((2.0, 0.0), (-5.0, 0.0)), start_delay_s=0.0, speed_mps=1.4, speed_variation=0.0, heading_wobble_rad=0.0)
    hit = run_episode(world, _trial((4.0, 0.0), human=walker), GoToGoal())
    assert hit.outcome == "D" and hit.min_human_m <= 0.0

    stuck = run_episode(world, _trial((1.0, 2.0)), GoToGoal(), Brake())
    assert stuck.outcome == "TO" and stuck.time_s == pytest.approx(12.0)
    assert stuck.interventions.all() and stuck.feasible.all() and np.allclose(stuck.u_safe[:, 0], -2.0)
    assert np.allclose(stuck.path[:, :2], stuck.path[0, :2]) and stuck.filter == "brake"


def _result(outcome: str, time_s: float, margin: float) -> EpisodeResult:
    empty = np.zeros((0, 2))
    return EpisodeResult(
        trial=_trial((0.0, 0.0)), policy="p", filter="f", outcome=outcome, time_s=time_s, min_distance_m=margin,
        min_static_m=margin, min_human_m=margin, path=np.zeros((1, 4)), human_path=np.zeros((1, 2)), u_nom=empty, u_safe=empty,
        interventions=np.zeros(0, bool), feasible=np.zeros(0, bool),
    )


def test_metrics_by_hand():
    results = [_result("success", 10.0, 0.4), _result("success", 20.0, 0.2), _result("S", 5.0, -0.01), _result("TO", 50.0, 0.6)]
    m = episode_metrics(results)
    assert m["SR"] == 0.5 and m["CFR"] == 0.75 and m["S"] == 0.25 and m["D"] == 0.0 and m["TO"] == 0.25
    assert m["margin_m"] == pytest.approx((0.4 + 0.2) / 4)
    assert m["T_s"] == pytest.approx((10.0 + 20.0 + 50.0 + 50.0) / 4)
    with pytest.raises(ValueError):
        episode_metrics([])


def test_video_has_one_frame_per_state(world, tmp_path):
    short = dataclasses.replace(world.config, time_limit_s=1.0)
    w = World((SCENE, tmp_path), short)
    walker = HumanBehavior(kind="crossing", waypoints=((0.0, -2.0), (0.0, 2.0)), start_delay_s=0.0, speed_mps=1.2)
    result = run_episode(w, _trial((3.0, 2.0), human=walker), GoToGoal())
    out = write_episode_video(result, SCENE, tmp_path, tmp_path / "ep.mp4", view_size=(96, 48))
    frames = imageio.mimread(out)
    assert len(frames) == len(result.path) == 11 and frames[0].std() > 5.0


def test_meshcat_view_follows_the_episode(world):
    try:
        from teacher_drake.world.meshcat_view import MeshcatView, watch_episode

        view = MeshcatView(SCENE)
    except RuntimeError as err:  # no free port in a sandbox
        pytest.skip(f"Meshcat could not start: {err}")
    result = watch_episode(view, world, _trial((1.0, 2.0)), GoToGoal(), realtime=False)
    assert result.outcome == "success" and view.url().startswith("http")


class BlindGoToGoal(GoToGoal):
    """GoToGoal declaring that it never reads the frames (as the expert and ``forward`` do)."""

    reads_frames = False


class BlindBrake(Brake):
    reads_frames = False


@pytest.fixture(scope="module")
def rendering_world(tmp_path_factory):
    return World((SCENE, tmp_path_factory.mktemp("yard-rgb")), WorldConfig(time_limit_s=2.0))


def _counting_renders(world, monkeypatch) -> list:
    calls = []
    render = world.drake.render
    monkeypatch.setattr(world.drake, "render", lambda *a, **k: calls.append(1) or render(*a, **k))
    return calls


@pytest.mark.parametrize(
    ("policy", "safety_filter", "kwargs", "renders"),
    [
        (BlindGoToGoal(), None, {}, False),  # nothing reads the frames: none rendered
        (BlindGoToGoal(), BlindBrake(), {}, False),
        (GoToGoal(), None, {}, True),  # a policy that does not say gets its frames
        (BlindGoToGoal(), Brake(), {}, True),  # so does a filter
        (BlindGoToGoal(), None, {"record": True}, True),  # the records hold frames
        (BlindGoToGoal(), None, {"on_step": lambda rec: None}, True),  # a video or live view may read them
    ],
)
def test_an_episode_renders_only_when_something_reads_the_frames(rendering_world, monkeypatch, policy, safety_filter, kwargs, renders):
    calls = _counting_renders(rendering_world, monkeypatch)
    result = run_episode(rendering_world, _trial((3.0, 2.0)), policy, safety_filter, **kwargs)
    steps = len(result.u_nom)
    assert steps > 0 and len(calls) == (steps + 1 if renders else 0)
    if kwargs.get("record"):
        assert result.records[-1].observation.robot.frames.std() > 5.0


def test_an_unrendered_episode_is_the_same_episode(rendering_world):
    walker = HumanBehavior(kind="crossing", waypoints=((0.0, -2.0), (0.0, 2.0)), start_delay_s=0.0, speed_mps=1.2)
    seen = run_episode(rendering_world, _trial((3.0, 2.0), human=walker), GoToGoal())
    blind = run_episode(rendering_world, _trial((3.0, 2.0), human=walker), BlindGoToGoal())
    assert blind.outcome == seen.outcome and blind.time_s == seen.time_s
    np.testing.assert_array_equal(blind.path, seen.path)
    np.testing.assert_array_equal(blind.human_path, seen.human_path)
    np.testing.assert_array_equal(blind.u_nom, seen.u_nom)
    # the next episode renders again: the flag is per episode, not left behind by the last one
    again = run_episode(rendering_world, _trial((3.0, 2.0)), BlindGoToGoal(), record=True)
    assert again.records[0].observation.robot.frames.std() > 5.0


def test_which_shipped_policies_and_filters_read_the_frames():
    from dcbf.evaluation.onnx_filter import OnnxWorldFilter
    from teacher_drake.baselines.nerf_cbf import NerfCBFFilter
    from teacher_drake.baselines.safer_splat import SaferSplatFilter
    from teacher_drake.cbf.teacher import TeacherFilter
    from teacher_drake.nominal.base import ForwardPolicy, RandomPolicy
    from teacher_drake.nominal.expert import ExpertPolicy
    from teacher_drake.nominal.il import ILPolicy
    from teacher_drake.nominal.rl import RLPolicy
    from teacher_drake.nominal.vint import VintPolicy
    from teacher_drake.policy import reads_frames

    # privileged or blind: an episode of these alone is not rendered
    assert not any(reads_frames(c) for c in (ExpertPolicy, ForwardPolicy, RandomPolicy, TeacherFilter, SaferSplatFilter, NerfCBFFilter))
    # RGB-only: they get every frame
    assert all(reads_frames(c) for c in (ILPolicy, RLPolicy, VintPolicy, OnnxWorldFilter))
    assert not reads_frames(None)

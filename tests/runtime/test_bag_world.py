"""A `dcbf eval` trial of the world, recorded as a ROS bag (frames, speed, nominal command as messages), replays to the
commands the world's own ONNX filter gave: the path a robot's recording takes is the path the evaluation took."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import onnx
import pytest
from bag_writer import Msg, write_bag
from runtime_probe import SPEC, probe_model

from student_edge.replay import replay_bag
from dcbf.evaluation.onnx_filter import INTERVENE_TOL as WORLD_INTERVENE_TOL
from dcbf.evaluation.onnx_filter import OnnxWorldFilter
from teacher_drake.nominal.registry import load_nominal
from teacher_drake.world.episode import run_episode
from teacher_drake.world.scenarios import sample_trial
from teacher_drake.world.simulation import World, WorldConfig

SCENE, STEPS, T0 = "lobby", 40, 50.0


class _Recorded:
    """The world's ONNX filter, with what it saw and said at each step kept: (frame at t, speed, u_nom, u_safe)."""

    def __init__(self, inner: OnnxWorldFilter) -> None:
        self.inner, self.name, self.steps = inner, inner.name, []

    def reset(self, trial) -> None:
        self.inner.reset(trial)
        self.steps = []

    def filter(self, obs, u_nom):
        u, info = self.inner.filter(obs, u_nom)
        self.steps.append((obs.robot.frames[-1].copy(), float(obs.robot.speed), np.asarray(u_nom, float).copy(), np.asarray(u, float).copy()))
        return u, info


def test_a_world_trial_recorded_as_a_bag_replays_to_the_worlds_commands(tmp_path):
    world = World(SCENE, WorldConfig())
    cfg = world.config
    spec = replace(SPEC, history_stride=cfg.history.stride_steps, control_period_s=cfg.history.control_period_s, fov_deg=world.camera.fov_x_deg,
                   image_height=world.camera.height, image_width=world.camera.width, v_max=cfg.limits.v_max)
    path = tmp_path / "world_probe.onnx"  # the closed-form probe filter, made for this world (it checks the match)
    onnx.save(probe_model(spec), str(path))
    recorded = _Recorded(OnnxWorldFilter(path, world))
    trial = sample_trial(SCENE, seed=0, index=2)
    result = run_episode(world, trial, load_nominal("expert", world), recorded, stop_when=lambda rec: "cut" if rec.step >= STEPS else None)
    assert len(recorded.steps) == len(result.u_safe) >= 20
    np.testing.assert_array_equal(np.array([s[3] for s in recorded.steps]), result.u_safe)

    period = cfg.history.control_period_s
    messages = []
    for k, (frame, speed, u_nom, _) in enumerate(recorded.steps):
        t = T0 + k * period  # the adapter stamps step k at k T; a bag's clock starts anywhere
        twist = (speed + u_nom[0] * period, u_nom[1])  # the nominal acceleration as the Twist a robot would have sent
        messages += [Msg("image", t, t + 0.001, frame), Msg("odom", t, t + 0.002, speed), Msg("cmd", t, t + 0.003, twist)]
    bag = write_bag(tmp_path / "trial", "mcap", messages, stamped_cmd=True)
    replayed = replay_bag(path, bag, tmp_path / "out")

    world_u = result.u_safe
    got = np.array([[r["u_safe_a"], r["u_safe_omega"]] for r in replayed.rows])
    assert got.shape == world_u.shape
    np.testing.assert_allclose(got, world_u, atol=1e-6, rtol=0)  # float tolerance: u_nom went through linear.x = v + a T and back
    np.testing.assert_allclose([[r["u_nom_a"], r["u_nom_omega"]] for r in replayed.rows], result.u_nom, atol=1e-9)
    assert [r["fail_safe"] for r in replayed.rows] == [None] * len(world_u)
    assert [r["intervened"] for r in replayed.rows] == list(result.interventions)
    assert replayed.rows[0]["v_mps"] == pytest.approx(recorded.steps[0][1])


def test_the_replay_counts_interventions_as_the_world_does():
    from student_edge.replay import INTERVENE_TOL

    assert INTERVENE_TOL == WORLD_INTERVENE_TOL

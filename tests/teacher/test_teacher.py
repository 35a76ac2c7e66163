"""The teacher end to end: rows from privileged observations, online filter, fallback, relabelling."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teacher_drake.cbf.barriers import dpcbf_terms, human_terms
from teacher_drake.config import ConfigError, from_dict
from teacher_drake.observation import Observation, PrivilegedObservation, RobotObservation
from teacher_drake.cbf.perception import ray_discs
from teacher_drake.policy import SafetyFilter
from teacher_drake.cbf.qp import solve_cbf_qp
from teacher_drake.world.robot import integrate
from teacher_drake.cbf.teacher import PrivilegedBatch, Teacher, TeacherConfig, TeacherFilter

CFG = TeacherConfig()
TEACHER = Teacher(CFG)
FAR_TRACK = np.array([[20.0, 20.0]] * 4)


def obs(x=(0.0, 0.0, 0.0, 0.5), hit=None, track=FAR_TRACK, visible=(False, False, False)):
    """Privileged observation; ``hit`` = (ray index, range) puts one static hit in view."""
    ranges = np.full(CFG.n_rays, np.inf)
    if hit is not None:
        ranges[hit[0]] = hit[1]
    return PrivilegedObservation(
        x=np.array(x, float), ray_bearings=CFG.ray_bearings(), ray_ranges=ranges,
        human_track=np.asarray(track, float), human_visible=np.array(visible), human_radius=0.3, stride_s=0.3,
    )


HUMAN_R = CFG.barrier_radius(CFG.limits.radius + 0.3, CFG.human_clearance)
"""The human barrier's combined radius for the 0.3 m human of ``obs``: R_s = s r = 0.25 + 0.3 + human_clearance m."""
AHEAD = CFG.n_rays // 2  # bearing +fov / (2 (n_rays - 1)), nearly straight ahead


def test_safe_command_unchanged():
    step = TEACHER.filter(obs(hit=(AHEAD, 6.0)), np.array([0.2, 0.1]))
    assert step.feasible and not step.intervened and not step.reason
    assert np.array_equal(step.u_safe, [0.2, 0.1])
    assert not step.active.any()
    assert step.min_h > 0.0 and np.isfinite(step.h[AHEAD]) and np.isinf(step.h[0])


def test_filtered_command_satisfies_every_row():
    o = obs(x=(0.0, 0.0, 0.0, 0.9), hit=(AHEAD, 0.8), track=[[2.0, 1.0], [2.0, 0.8], [2.0, 0.6], [2.0, 0.4]], visible=(True, True, True))
    step = TEACHER.filter(o, np.array([1.0, 0.0]))
    rows = TEACHER.constraints(PrivilegedBatch.from_observations([o]))
    assert step.feasible and step.intervened
    assert rows.valid[0, AHEAD] and rows.valid[0, -1] and rows.valid[0].sum() == 2
    slack = rows.G[0] @ step.u_safe - rows.b[0]
    assert slack[rows.valid[0]].min() >= -1e-9
    assert step.active[AHEAD] or step.active[-1]
    assert step.u_safe[0] < 1.0


def test_rows_are_the_barrier_terms():
    o = obs(x=(0.5, -0.2, 0.3, 0.6), hit=(3, 1.7), track=[[3.0, 0.0], [2.8, 0.0], [2.6, 0.1], [2.4, 0.1]], visible=(True, True, False))
    rows = TEACHER.constraints(PrivilegedBatch.from_observations([o]))
    disc = ray_discs(o.x, o.ray_bearings, o.ray_ranges, CFG.ray_disc_radius).p_WO[3]
    t = dpcbf_terms(o.x, disc, np.zeros(2), CFG.barrier_radius(CFG.limits.radius + CFG.ray_disc_radius, CFG.static_clearance), CFG.barrier)
    assert rows.h[0, 3] == t.h and np.array_equal(rows.G[0, 3], t.lg_h)
    assert rows.b[0, 3] == pytest.approx(-t.lf_h - CFG.alpha * t.h, abs=0.0)
    # Human last seen at t-D: v^ from t-2D -> t-D, extrapolated one stride.
    v_hat = (np.array([2.6, 0.1]) - [2.8, 0.0]) / 0.3
    hu = human_terms(o.x, np.array([2.6, 0.1]) + 0.3 * v_hat, v_hat, HUMAN_R, CFG.sigma_par, CFG.sigma_perp, CFG.beta)
    assert rows.h[0, -1] == pytest.approx(hu.h, rel=1e-12)
    assert rows.sigma_h[0] == pytest.approx(hu.sigma_h, rel=1e-12)
    assert np.all(rows.b[0, ~rows.valid[0]] == -np.inf) and np.all(rows.G[0, ~rows.valid[0]] == 0.0)


def test_unseen_human_has_no_row():
    rows = TEACHER.constraints(PrivilegedBatch.from_observations([obs(track=[[1.0, 0.0]] * 4)]))
    assert not rows.valid[0, -1] and rows.b[0, -1] == -np.inf


def test_infeasible_uses_braking_fallback():
    # A human running at the robot at 3 m/s from 0.9 m while the robot drives at it: no admissible command.
    track = [[1.8, 0.0], [1.8, 0.0], [1.8, 0.0], [0.9, 0.0]]
    step = TEACHER.filter(obs(x=(0.0, 0.0, 0.0, 1.0), track=track, visible=(True, True, True)), np.array([0.5, 0.3]))
    assert not step.feasible and step.reason == "infeasible" and step.intervened
    assert step.u_safe[0] == CFG.limits.a_min
    assert abs(step.u_safe[1]) <= CFG.limits.omega_max


def test_non_finite_input_brakes_wrong_shape_raises():
    step = TEACHER.filter(obs(x=(0.0, np.nan, 0.0, 0.5)), np.array([0.5, 0.0]))
    assert not step.feasible and step.reason == "non-finite input: x"
    assert np.array_equal(step.u_safe, [CFG.limits.a_min, 0.0])
    assert TEACHER.filter(obs(), np.array([np.nan, 0.0])).reason == "non-finite input: u_nom"
    with pytest.raises(ValueError, match="u_nom must have shape"):
        TEACHER.filter(obs(), np.zeros(3))
    with pytest.raises(ValueError, match="n_rays"):
        Teacher(TeacherConfig(n_rays=8)).filter(obs(), np.zeros(2))


def test_relabel_matches_online_filter_and_reuses_rows():
    rng = np.random.default_rng(0)
    observations = [
        obs(x=(0.0, 0.0, rng.uniform(-0.3, 0.3), rng.uniform(0, 1)), hit=(int(rng.integers(CFG.n_rays)), rng.uniform(0.4, 3.0)),
            track=[[2.0, 1.0], [2.0, 0.8], [2.0, 0.6], [2.0, 0.4]], visible=(False, False, bool(rng.integers(2))))
        for _ in range(20)
    ]
    rows = TEACHER.constraints(PrivilegedBatch.from_observations(observations))
    cand = rng.uniform(CFG.u_min - 0.5, CFG.u_max + 0.5, (20, 7, 2))
    res = TEACHER.relabel(rows, cand)
    assert res.u_safe.shape == (20, 7, 2) and res.feasible.shape == (20, 7)
    for i in range(0, 20, 4):
        for k in range(0, 7, 3):
            step = TEACHER.filter(observations[i], cand[i, k])
            assert step.feasible == res.feasible[i, k]
            if step.feasible:
                np.testing.assert_array_equal(step.u_safe, res.u_safe[i, k])
                assert step.intervened == res.intervened[i, k]
    flat = TEACHER.relabel(rows, cand.reshape(-1, 2), state_index=np.repeat(np.arange(20), 7))
    np.testing.assert_array_equal(flat.u_safe.reshape(20, 7, 2), res.u_safe)
    with pytest.raises(ValueError, match="u_cand must have shape"):
        TEACHER.relabel(rows, cand[:3])


def test_teacher_filter_is_a_safety_filter():
    f = TeacherFilter()
    assert isinstance(f, SafetyFilter) and f.name == "teacher"
    f.reset(None)
    robot = RobotObservation(frames=np.zeros((3, 4, 4, 3), np.uint8), speed=0.5, goal_R=np.array([5.0, 0.0]))
    u, info = f.filter(Observation(robot=robot, privileged=obs(hit=(AHEAD, 0.5))), np.array([1.0, 0.0]))
    assert info["intervened"] and info["feasible"] and AHEAD in info["active_rows"]
    assert {"fallback", "min_h", "reason"} <= set(info) and u[0] < 1.0


def test_config_strict_and_validated():
    cfg = from_dict(TeacherConfig, {"alpha": 2.0, "limits": {"a_min": -3.0}, "barrier": {"k_mu": 0.7}})
    assert cfg.alpha == 2.0 and cfg.limits.a_min == -3.0 and cfg.barrier.k_mu == 0.7 and cfg.n_rays == 32
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(TeacherConfig, {"alhpa": 2.0})
    with pytest.raises(ValueError, match="sigma_perp"):
        TeacherConfig(sigma_par=0.1, sigma_perp=0.2)
    assert CFG.ray_bearings()[0] == pytest.approx(-CFG.fov_rad / 2)


def test_package_import_stays_light():
    code = (
        "import sys, teacher_drake, dcbf.cli; dcbf.cli.build_parser(); "
        "assert 'casadi' not in sys.modules and 'numba' not in sys.modules and 'pydrake' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_batch_shapes_checked_by_name():
    batch = PrivilegedBatch.from_observations([obs(), obs()])
    bad = PrivilegedBatch(**{**batch.__dict__, "ray_ranges": batch.ray_ranges[:, :-1]})
    with pytest.raises(ValueError, match="ray_ranges must have shape"):
        TEACHER.constraints(bad)
    bad = PrivilegedBatch(**{**batch.__dict__, "human_track": batch.human_track[:1]})
    with pytest.raises(ValueError, match="human_track must have shape"):
        TEACHER.constraints(bad)
    with pytest.raises(ValueError, match="disagree in shape"):
        PrivilegedBatch.from_observations([obs(), PrivilegedObservation(**{**obs().__dict__, "ray_ranges": np.ones(3)})])


def test_robot_at_rest_inside_safety_radius_may_not_creep_closer():
    # Wall hit straight ahead at 0.26 m: the disc behind it is inside R_s = 1.05 (0.25 + 0.05) m.
    # A robot at rest there has h < 0; the teacher must forbid accelerating towards the wall
    # (the forward joystick's a = +1) while leaving turning away free. Backing off (a < 0) is what the
    # barrier asks, but a robot at rest cannot reverse: the state is infeasible and the filter brakes,
    # which the plant realises as staying at rest.
    o = obs(x=(0.0, 0.0, 0.0, 0.0), hit=(AHEAD, 0.26))
    step = TEACHER.filter(o, np.array([1.0, 0.0]))
    assert step.min_h < 0.0
    assert not step.feasible and step.intervened and step.reason == "infeasible"
    assert step.u_safe[0] == CFG.limits.a_min
    turning = TEACHER.filter(o, np.array([-1.0, 1.2]))
    assert turning.u_safe[1] == pytest.approx(1.2, abs=1e-9)
    # Outside R_s at rest, gentle acceleration stays allowed (h = mu > 0, a <= alpha mu / cos(bearing)).
    free = TEACHER.filter(obs(x=(0.0, 0.0, 0.0, 0.0), hit=(AHEAD, 0.6)), np.array([0.1, 0.0]))
    assert free.min_h > 0.0 and not free.intervened


def test_default_config_matches_the_default_world():
    """The default teacher accepts the default world's rays (same field of view, ray count and limits)."""
    from teacher_drake.world.scene import CameraConfig
    from teacher_drake.world.simulation import WorldConfig

    world = WorldConfig()
    assert CFG.fov_rad == pytest.approx(np.deg2rad(CameraConfig().fov_x_deg), abs=1e-12)
    assert CFG.n_rays == world.n_rays and CFG.limits == world.limits


# -- labels the robot can execute (issue 10) --------------------------------------------------------


def test_single_sighting_uses_zero_velocity_and_isotropic_covariance():
    # Seen only at t-D: no velocity from inside the history, so v^ = 0 at p(t-D) and Sigma = sigma_par^2 I.
    track = [[3.0, 0.0], [2.8, 0.0], [2.6, 0.1], [2.4, 0.1]]
    o = obs(x=(0.5, -0.2, 0.3, 0.6), track=track, visible=(False, True, False))
    rows = TEACHER.constraints(PrivilegedBatch.from_observations([o]))
    r = HUMAN_R
    hu = human_terms(o.x, np.array([2.6, 0.1]), np.zeros(2), r, CFG.sigma_par, CFG.sigma_par, CFG.beta)
    assert rows.h[0, -1] == pytest.approx(hu.h, rel=1e-12) and rows.sigma_h[0] == pytest.approx(hu.sigma_h, rel=1e-12)
    # The anisotropic covariance would give a different (smaller) margin: the fallback is the largest one.
    aniso = human_terms(o.x, np.array([2.6, 0.1]), np.zeros(2), r, CFG.sigma_par, CFG.sigma_perp, CFG.beta)
    assert hu.sigma_h >= aniso.sigma_h - 1e-12


def test_human_uses_actual_time_gaps_at_episode_start():
    # One control period after reset with D = 3 steps: the frames are (step 0, step 0, step 1), ages (0.1, 0.1, 0).
    track = [[2.0, 0.0], [2.0, 0.0], [2.0, 0.0], [1.9, 0.0]]
    o = obs(x=(0.0, 0.0, 0.0, 0.5), track=track, visible=(True, True, True))
    early = PrivilegedObservation(**{**o.__dict__, "history_age_s": np.array([0.1, 0.1, 0.0])})
    rows = TEACHER.constraints(PrivilegedBatch.from_observations([early]))
    hu = human_terms(early.x, np.array([1.9, 0.0]), np.array([-1.0, 0.0]), HUMAN_R, CFG.sigma_par, CFG.sigma_perp, CFG.beta)
    assert rows.h[0, -1] == pytest.approx(hu.h, rel=1e-12)


def test_acceleration_bounded_by_what_one_period_realises():
    # At rest with a human approaching head-on, the static box allows a reversing command (a < 0) that
    # the plant ignores; the realisable box [max(a_min, -v/T), min(a_max, (v_max - v)/T)] flags the state.
    track = [[2.6, 0.0], [2.4, 0.0], [2.2, 0.0], [2.0, 0.0]]
    o = obs(x=(0.0, 0.0, 0.0, 0.0), track=track, visible=(True, True, True))
    rows = TEACHER.constraints(PrivilegedBatch.from_observations([o]))
    static = solve_cbf_qp(np.zeros((1, 2)), rows.G, rows.b, CFG.u_min, CFG.u_max)
    assert static.ok[0] and static.u[0, 0] < 0.0
    assert not TEACHER.relabel(rows, np.zeros((1, 1, 2))).feasible[0, 0]
    assert not TEACHER.filter(o, np.zeros(2)).feasible
    np.testing.assert_array_equal(rows.u_min[0], [0.0, -CFG.limits.omega_max])


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-3.0, 2.0), st.floats(-2.0, 2.0), st.floats(0.3, 4.0), st.integers(0, 31))
def test_every_feasible_label_is_executed_as_written(v, a, omega, hit, ray):
    # Property: the plant (exact integration, speed clipped to [0, v_max]) realises a feasible label's
    # acceleration over one control period, so v(T) = v + a T without clipping.
    o = obs(x=(0.0, 0.0, 0.0, v), hit=(ray, hit))
    res = TEACHER.relabel(TEACHER.constraints(PrivilegedBatch.from_observations([o])), np.array([[[a, omega]]]))
    if res.feasible[0, 0]:
        u = res.u_safe[0, 0]
        x = integrate(np.array([0.0, 0.0, 0.0, v]), u, CFG.control_period_s, CFG.limits.v_max)
        assert x[3] == pytest.approx(v + u[0] * CFG.control_period_s, abs=1e-9)
        assert CFG.limits.a_min <= u[0] <= CFG.limits.a_max and abs(u[1]) <= CFG.limits.omega_max + 1e-12


def test_action_box_matches_world():
    from teacher_drake.cbf.teacher import teacher_config_for
    from teacher_drake.observation import HistoryConfig
    from teacher_drake.world.simulation import World, WorldConfig

    world = World("lobby", WorldConfig(history=HistoryConfig(control_period_s=0.2), render=False))
    cfg = teacher_config_for(world)
    assert cfg.control_period_s == 0.2 and cfg.limits.v_max == world.config.limits.v_max
    lo, hi = cfg.action_box(np.array([0.0, 0.1, 0.95, 1.0, 1.2]))
    np.testing.assert_allclose(lo[:, 0], [0.0, -0.5, -2.0, -2.0, -2.0])
    np.testing.assert_allclose(hi[:, 0], [1.0, 1.0, 0.25, 0.0, 0.0])
    assert np.all(lo[:, 1] == -cfg.limits.omega_max) and np.all(hi[:, 1] == cfg.limits.omega_max)


@st.composite
def _random_state(draw):
    """A privileged observation anywhere the teacher may meet one: rays hitting or not, the human seen 0-3 times,
    evenly or unevenly aged history frames, and a command inside or outside the box."""
    f = lambda lo, hi: draw(st.floats(lo, hi, allow_nan=False))  # noqa: E731
    n = CFG.n_rays
    ranges = np.array([f(0.0, 6.0) if draw(st.booleans()) else np.inf for _ in range(n)])
    p_WH = np.array([f(-3.0, 3.0), f(-3.0, 3.0)])
    track = p_WH + np.cumsum([[f(-0.4, 0.4), f(-0.4, 0.4)] for _ in range(4)], axis=0)
    visible = np.array([draw(st.booleans()) for _ in range(3)])
    stride = f(0.05, 0.5)
    ages = None if draw(st.booleans()) else np.array(sorted([f(0.0, 1.0), f(0.0, 1.0)], reverse=True) + [0.0])
    o = PrivilegedObservation(
        x=np.array([f(-2.0, 2.0), f(-2.0, 2.0), f(-np.pi, np.pi), f(0.0, 1.0)]), ray_bearings=CFG.ray_bearings(), ray_ranges=ranges,
        human_track=track, human_visible=visible, human_radius=f(0.15, 0.4), stride_s=stride, history_age_s=ages,
    )
    return o, np.array([f(-3.0, 2.0), f(-2.0, 2.0)])


@settings(max_examples=300, deadline=None)
@given(_random_state())
def test_single_state_filter_equals_the_batched_path(case):
    # The online path skips the batch's broadcasting and checks; it must still give the batched answer bit for bit.
    o, u_nom = case
    try:
        slow = TEACHER.filter_batched(o, u_nom)
    except ValueError:  # degenerate input (history ages a denormal apart): both refuse it
        with pytest.raises(ValueError):
            TEACHER.filter(o, u_nom)
        return
    fast = TEACHER.filter(o, u_nom)
    assert (fast.feasible, fast.intervened, fast.reason) == (slow.feasible, slow.intervened, slow.reason)
    np.testing.assert_array_equal(fast.u_safe, slow.u_safe)
    np.testing.assert_array_equal(fast.h, slow.h)
    np.testing.assert_array_equal(fast.active, slow.active)
    assert fast.min_h == slow.min_h

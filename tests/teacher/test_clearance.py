"""The teacher's stated clearances: at rest its barriers are zero exactly the stated distance beyond contact.

Hand case: a robot at rest (v = 0) before a static hit or a standing human has v_rel = 0, so the DP-CBF is
h = mu = k_mu c d / (d^2 + eps_d^2)^(1/4) with d = ||p_rel||^2 - R_s^2: zero where the centre distance is R_s,
negative inside, positive outside. A ray disc of radius 0.05 m sits beyond the hit, so the hit is at R_s - 0.05 m
from the robot's centre; with R_s = robot radius + disc radius + clearance the hit is at 0.25 m + clearance.
"""

from __future__ import annotations

import numpy as np
import pytest

from teacher_drake.cbf.teacher import LEGACY_CLEARANCES, PrivilegedBatch, Teacher, TeacherConfig, recorded_teacher_config
from teacher_drake.observation import PrivilegedObservation

AHEAD = 16
FAR_TRACK = np.array([[20.0, 20.0]] * 4)


def at_rest(config: TeacherConfig, hit: float | None = None, human_at: float | None = None) -> PrivilegedObservation:
    """A robot at rest at the origin facing +x; a static hit ``hit`` m along ray AHEAD, a standing human ``human_at`` m ahead."""
    ranges = np.full(config.n_rays, np.inf)
    if hit is not None:
        ranges[AHEAD] = hit
    track = FAR_TRACK if human_at is None else np.array([[human_at, 0.0]] * 4)
    return PrivilegedObservation(x=np.zeros(4), ray_bearings=config.ray_bearings(), ray_ranges=ranges, human_track=track,
                                 human_visible=np.array([human_at is not None] * 3), human_radius=0.3, stride_s=0.3)


def static_h(config: TeacherConfig, hit: float) -> tuple[float, float]:
    """(online, batched) static barrier value of ray AHEAD, m/s."""
    teacher, o = Teacher(config), at_rest(config, hit=hit)
    return float(teacher.filter(o, np.zeros(2)).h[AHEAD]), float(teacher.constraints(PrivilegedBatch.from_observations([o])).h[0, AHEAD])


def test_barrier_radius_by_hand():
    config = TeacherConfig(static_clearance=0.15)
    assert config.barrier_radius(0.30, 0.15) == pytest.approx(0.45 / 1.05, abs=1e-15)
    assert config.barrier.s * config.barrier_radius(0.30, 0.15) == pytest.approx(0.45, abs=1e-15)
    # the legacy clearances reproduce the published radii bit for bit: R_s = 1.05 (0.25 + 0.05) and 1.05 (0.25 + 0.25)
    assert TeacherConfig().barrier_radius(0.25 + 0.05, LEGACY_CLEARANCES["static_clearance"]) == 0.25 + 0.05
    assert TeacherConfig().barrier_radius(0.25 + 0.25, LEGACY_CLEARANCES["human_clearance"]) == 0.25 + 0.25
    # the defaults: 10 cm from static geometry (issue 36), 2.5 cm from the human
    assert (TeacherConfig().static_clearance, TeacherConfig().human_clearance) == (0.10, 0.025)


def test_a_record_without_clearances_is_the_teacher_it_was_collected_with():
    from teacher_drake.config import to_dict

    record = {k: v for k, v in to_dict(TeacherConfig(beta=0.5)).items() if k not in LEGACY_CLEARANCES}
    old = recorded_teacher_config(record)
    assert (old.static_clearance, old.human_clearance, old.beta) == (0.015, 0.025, 0.5)
    assert recorded_teacher_config(to_dict(TeacherConfig(static_clearance=0.3))).static_clearance == 0.3


@pytest.mark.parametrize("clearance", [0.015, 0.15, 0.4])
def test_static_barrier_zero_at_the_stated_clearance(clearance):
    config = TeacherConfig(static_clearance=clearance)
    stop = 0.25 + clearance  # robot radius + clearance: the hit's distance from the centre where the robot may rest
    for h in static_h(config, stop):
        assert h == pytest.approx(0.0, abs=1e-9)
    assert all(h < -1e-3 for h in static_h(config, stop - 0.01))
    assert all(h > 1e-3 for h in static_h(config, stop + 0.01))


def test_human_barrier_zero_at_the_stated_clearance():
    config = TeacherConfig(human_clearance=0.3, beta=0.0)  # beta 0: no velocity margin, h~ = h
    teacher = Teacher(config)
    stop = 0.25 + 0.3 + 0.3  # robot radius + human radius + clearance, centre to centre
    for at, sign in ((stop, 0.0), (stop - 0.01, -1.0), (stop + 0.01, 1.0)):
        o = at_rest(config, human_at=at)
        online = float(teacher.filter(o, np.zeros(2)).h[-1])
        batched = float(teacher.constraints(PrivilegedBatch.from_observations([o])).h[0, -1])
        for h in (online, batched):
            assert (h == pytest.approx(0.0, abs=1e-9)) if sign == 0.0 else (np.sign(h) == sign and abs(h) > 1e-3)


def test_negative_clearance_refused():
    with pytest.raises(ValueError, match="static_clearance"):
        TeacherConfig(static_clearance=-0.01)
    with pytest.raises(ValueError, match="human_clearance"):
        TeacherConfig(human_clearance=float("nan"))

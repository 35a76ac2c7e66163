"""World stepping: collisions at the right step, the observation contract, Drake as the distance reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teacher_drake.world.human import HumanBehavior, HumanWalker
from teacher_drake.observation import Observation
from teacher_drake.world.scenarios import Trial, sample_trial
from teacher_drake.world.scene import Obstacle, Scene, load_scene
from teacher_drake.world.scene_geometry import Footprints
from teacher_drake.world.simulation import World, WorldConfig

WALL_FACE_X = 3.92
SCENE = Scene(
    name="corridor",
    boundary=((-5.0, -3.0), (5.0, -3.0), (5.0, 3.0), (-5.0, 3.0)),
    obstacles=(Obstacle("wall", "box", 2.0, center=(WALL_FACE_X + 0.1, 0.0), size=(0.2, 6.0), color=(0.7, 0.3, 0.2)),),
)


def _trial(human: HumanBehavior, start=(0.0, 0.0, 0.0), goal=(-4.0, 2.0)) -> Trial:
    return Trial(scene=SCENE.name, seed=0, index=0, start=start, goal=goal, human=human)


PARKED = HumanBehavior(kind="crossing", waypoints=((-4.0, -2.5),), start_delay_s=0.0, speed_mps=1.0)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return World((SCENE, tmp_path_factory.mktemp("corridor")), WorldConfig())


def test_driving_into_a_wall_is_S_at_the_right_step(world):
    """Full throttle from rest: s(t) = t^2/2 until v_max = 1 m/s at t = 1 s, then s = t - 0.5."""
    world.reset(_trial(PARKED))
    x_contact = WALL_FACE_X - world.config.limits.radius
    t_contact = 1.0 + (x_contact - 0.5)
    physics_step = math.ceil(t_contact / world.config.physics_dt_s - 1e-9)
    expected = math.ceil(physics_step / world.config.substeps)
    records = [world.step(np.array([1.0, 0.0])) for _ in range(expected + 2)]
    first = next(r for r in records if r.collision_static)
    assert first.step == expected
    assert all(r.d_static_m > 0.0 for r in records[: expected - 1])
    assert not any(r.collision_human for r in records)
    t_end = expected * world.config.history.control_period_s  # the deepest point of the step is its end
    assert first.d_static_m == pytest.approx(x_contact - (t_end - 0.5), abs=1e-9)


HEAD_ON = HumanBehavior(kind="head_on", waypoints=((-3.0, 0.0), (3.0, 0.0)), start_delay_s=0.0, speed_mps=1.0, speed_variation=0.0, heading_wobble_rad=0.0)


def test_human_walking_into_the_robot_is_D(tmp_path):
    world = World((SCENE, tmp_path), WorldConfig(human_avoids_stopped_robot=False))
    walker_spec = HEAD_ON
    world.reset(_trial(walker_spec))
    # the same walker alone says when the discs (0.25 + 0.25) first touch
    walker = HumanWalker(walker_spec, Footprints.from_scene(SCENE))
    k = 0
    while np.linalg.norm(walker.state.p_WH) > 0.5:
        walker.step(world.config.physics_dt_s)
        k += 1
    expected = math.ceil(k / world.config.substeps)
    records = [world.step(np.zeros(2)) for _ in range(expected + 1)]
    first = next(r for r in records if r.collision_human)
    assert first.step == expected and not first.collision_static
    assert records[expected - 2].d_human_m > 0.0
    assert first.d_human_m == pytest.approx(np.linalg.norm(first.p_WH) - 0.5, abs=0.06)


def test_human_walks_around_a_robot_at_rest_but_not_a_moving_one(world):
    world.reset(_trial(HEAD_ON))
    standing = [world.step(np.zeros(2)) for _ in range(60)]
    assert all(not r.collision_human for r in standing)
    assert min(r.d_human_m for r in standing) > 0.0
    assert standing[-1].p_WH[0] > 1.0  # it got past the robot
    # A robot creeping towards the walker at 0.1 m/s is not avoided: the same walker hits it.
    world.reset(_trial(HEAD_ON, start=(0.0, 0.0, np.pi)))
    assert world.step(np.array([1.0, 0.0])).x[3] == pytest.approx(0.1)
    moving = [world.step(np.zeros(2)) for _ in range(40)]
    assert any(r.collision_human for r in moving)


def test_observation_contract_and_history(world):
    human = HumanBehavior(kind="crossing", waypoints=((3.0, -2.0), (3.0, 2.0)), start_delay_s=0.0, speed_mps=1.2)
    obs = world.reset(_trial(human, start=(0.0, 0.0, 0.2), goal=(-4.0, 2.0)))
    assert isinstance(obs, Observation)
    cam = SCENE.camera
    D = world.config.history.stride_steps
    frames, tracks, visible = [world.render_frame()], [], []
    records = []
    for _ in range(3 * D + 1):
        rec = world.step(np.array([0.2, -0.2]))
        records.append(rec)
        frames.append(rec.observation.robot.frames[-1])
    last = records[-1].observation
    k = records[-1].step
    assert last.robot.frames.shape == (3, cam.height, cam.width, 3) and last.robot.frames.dtype == np.uint8
    assert np.array_equal(last.robot.frames[0], frames[k - 2 * D]) and np.array_equal(last.robot.frames[1], frames[k - D])
    p = last.privileged
    assert p.x.shape == (4,) and np.allclose(p.x, records[-1].x)
    assert p.ray_ranges.shape == p.ray_bearings.shape == (world.config.n_rays,)
    assert np.isclose(p.ray_bearings[-1] - p.ray_bearings[0], np.deg2rad(cam.fov_x_deg))
    assert np.allclose(p.human_track[-1], records[-1].p_WH) and np.allclose(p.human_track[0], records[k - 1 - 3 * D].p_WH)
    assert p.human_visible.shape == (3,) and p.human_visible[-1]  # the human walks across in front of the robot
    assert p.stride_s == pytest.approx(0.3) and p.human_radius == 0.25
    # goal in the robot frame: rotate the world offset by -psi
    psi = p.x[2]
    d = np.array([-4.0, 2.0]) - p.x[:2]
    assert np.allclose(last.robot.goal_R, [np.cos(psi) * d[0] + np.sin(psi) * d[1], -np.sin(psi) * d[0] + np.cos(psi) * d[1]])
    assert last.robot.speed == pytest.approx(p.x[3])
    assert frames[-1].std() > 5.0  # the wall and the human are in view, not a blank image
    assert np.allclose(p.history_age_s, [2 * D * 0.1, D * 0.1, 0.0])


def test_history_ages_at_episode_start_match_the_frames(world):
    # Before 2D steps the history indices clamp at step 0: the frames, the track and the ages agree.
    human = HumanBehavior(kind="crossing", waypoints=((3.0, -2.0), (3.0, 2.0)), start_delay_s=0.0, speed_mps=1.2)
    obs = world.reset(_trial(human, start=(0.0, 0.0, 0.2), goal=(-4.0, 2.0)))
    D, T = world.config.history.stride_steps, world.config.history.control_period_s
    assert np.allclose(obs.privileged.history_age_s, 0.0)
    positions = [obs.privileged.human_track[-1].copy()]
    frames = [obs.robot.frames[-1]]
    for k in range(1, 2 * D + 2):
        o = world.step(np.array([0.2, 0.0])).observation
        positions.append(o.privileged.human_track[-1].copy())
        frames.append(o.robot.frames[-1])
        steps = [max(0, k - 2 * D), max(0, k - D), k]
        np.testing.assert_allclose(o.privileged.history_age_s, [(k - i) * T for i in steps], atol=1e-12)
        for j, i in enumerate(steps):
            assert np.array_equal(o.robot.frames[j], frames[i])
            np.testing.assert_allclose(o.privileged.human_track[j + 1], positions[i])


def test_human_behind_the_wall_is_not_visible(world):
    hidden = HumanBehavior(kind="crossing", waypoints=((4.6, 0.0),), start_delay_s=0.0, speed_mps=1.0)
    world.reset(_trial(hidden))
    assert not world.step(np.zeros(2)).observation.privileged.human_visible[-1]
    behind = HumanBehavior(kind="crossing", waypoints=((-3.0, 0.0),), start_delay_s=0.0, speed_mps=1.0)
    world.reset(_trial(behind))
    assert not world.step(np.zeros(2)).observation.privileged.human_visible[-1]


def test_footprint_distances_match_drake_along_an_episode():
    scene, folder = load_scene("lobby")
    trial = sample_trial(scene, 3, 1)
    runs = []
    for backend in ("footprints", "drake"):
        w = World((scene, folder), WorldConfig(distances=backend, render=False))
        w.reset(trial)
        runs.append([w.step(np.array([0.5, 0.4 * np.sin(0.2 * k)])) for k in range(40)])
    for a, b in zip(*runs, strict=True):
        if min(a.d_static_m, a.d_human_m) < -0.05:
            break  # Drake's cylinder-cylinder EPA is only a reference for shallow contact
        assert a.d_static_m == pytest.approx(b.d_static_m, abs=1e-4)
        assert a.d_human_m == pytest.approx(b.d_human_m, abs=1e-4)


def test_bad_config_and_trial_are_clear_errors(world):
    with pytest.raises(ValueError, match="divide"):
        WorldConfig(physics_dt_s=0.03)
    with pytest.raises(ValueError, match="scene"):
        world.reset(Trial(scene="elsewhere", seed=0, index=0, start=(0, 0, 0), goal=(1, 1), human=PARKED))
    world.reset(_trial(PARKED))
    with pytest.raises(ValueError, match="finite"):
        world.step(np.array([np.inf, 0.0]))

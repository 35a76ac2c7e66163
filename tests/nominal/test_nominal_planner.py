"""The expert's grid planner and path tracker on a hand-built scene whose answer is known."""

from types import SimpleNamespace

import numpy as np
import pytest

from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.expert import ExpertPolicy
from teacher_drake.nominal.planner import GridMap, PlannerConfig, clearance
from teacher_drake.world.scene import Obstacle, Scene
from teacher_drake.world.scene_geometry import Footprints

# A 10 m x 6 m room split by a wall at x = 5 from y = 0 to y = 4: the only way across is the gap 4 < y < 6.
WALL_SCENE = Scene(
    name="wall",
    boundary=((0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0)),
    obstacles=(Obstacle(name="wall", shape="box", height=1.0, center=(5.0, 2.0), size=(0.4, 4.0)),),
)
EMPTY_SCENE = Scene(name="empty", boundary=WALL_SCENE.boundary)
LIMITS = RobotLimits()


def test_nominal_planner_path_goes_through_the_gap_and_keeps_clearance():
    grid = GridMap(WALL_SCENE, LIMITS.radius, PlannerConfig())
    path = grid.plan_to(np.array([8.0, 2.0])).path_from(np.array([2.0, 2.0]))
    assert np.allclose(path[-1], [8.0, 2.0])
    crossing = path[np.argmin(np.abs(path[:, 0] - 5.0))]
    assert 4.0 + LIMITS.radius < crossing[1] < 6.0 - LIMITS.radius
    # Clearance of every cell on the path exceeds radius + margin (the map is inflated).
    cells = [grid.cell_of(p) for p in path[:-1]]
    assert min(grid.clearance[i, j] for i, j in cells) > LIMITS.radius + grid.config.margin_m


def test_nominal_planner_geodesic_distance_in_an_empty_room_is_the_straight_line():
    grid = GridMap(EMPTY_SCENE, LIMITS.radius, PlannerConfig(wall_cost_gain=0.0))
    field = grid.plan_to(np.array([7.95, 3.05]))  # both ends on cell centres of one row: a straight path
    assert field.geodesic_distance(np.array([2.05, 3.05])) == pytest.approx(5.9, abs=1e-9)
    # Around the wall the geodesic is much longer than the 6 m straight line.
    wall = GridMap(WALL_SCENE, LIMITS.radius, PlannerConfig()).plan_to(np.array([8.0, 2.0]))
    assert wall.geodesic_distance(np.array([2.0, 2.0])) > 9.0


def test_nominal_planner_rejects_a_scene_without_free_space():
    tiny = Scene(name="tiny", boundary=((0.0, 0.0), (0.4, 0.0), (0.4, 0.4), (0.0, 0.4)))
    with pytest.raises(ValueError, match="no free cell"):
        GridMap(tiny, LIMITS.radius)


def _drive(policy, start, goal, scene_name, seconds=40.0):
    """Unicycle at 20 Hz physics, commands held for a 10 Hz control step; returns the trajectory (K, 4)."""
    policy.reset(SimpleNamespace(scene=scene_name, start=start, goal=goal, seed=0, index=0))
    x = np.array([*start, 0.0])
    xs = [x.copy()]
    for _ in range(int(seconds / 0.1)):
        obs = SimpleNamespace(privileged=SimpleNamespace(x=x.copy()), robot=SimpleNamespace(speed=x[3]))
        a, omega = policy.act(obs)
        assert LIMITS.a_min <= a <= LIMITS.a_max and abs(omega) <= LIMITS.omega_max
        for _ in range(2):
            x = x + 0.05 * np.array([x[3] * np.cos(x[2]), x[3] * np.sin(x[2]), omega, a])
            x[3] = np.clip(x[3], 0.0, LIMITS.v_max)
        xs.append(x.copy())
        if np.hypot(*(x[:2] - goal)) < 1.0:
            break
    return np.array(xs)


def test_nominal_expert_drives_around_the_wall_to_the_goal_without_touching_it():
    expert = ExpertPolicy(scene=WALL_SCENE)
    goal = np.array([8.0, 2.0])
    xs = _drive(expert, (2.0, 2.0, 0.0), goal, "wall")
    assert np.hypot(*(xs[-1, :2] - goal)) < 1.0
    assert clearance(Footprints.from_scene(WALL_SCENE), xs[:, :2]).min() > LIMITS.radius
    assert len(xs) * 0.1 < 25.0  # ~11 m of path at up to 0.8 m/s


def test_nominal_expert_needs_reset_before_act():
    with pytest.raises(RuntimeError, match="before reset"):
        ExpertPolicy(scene=WALL_SCENE).act(SimpleNamespace(privileged=SimpleNamespace(x=np.zeros(4))))


def test_nominal_expert_refuses_a_trial_of_another_scene():
    with pytest.raises(ValueError, match="built for scene 'wall'"):
        ExpertPolicy(scene=WALL_SCENE).reset(SimpleNamespace(scene="lobby", start=(1.0, 1.0, 0.0), goal=(2.0, 2.0), index=0))

"""Walls from fused dense surface points (W, m, z up): a room whose walls seen head-on are thick with depth noise and
whose wall seen only at grazing angles has a few hundred points (issue 26: 26 of 48 walls found)."""

from dataclasses import replace

import numpy as np

from reconstruct.config import ObstaclesConfig
from reconstruct.obstacles.walls import find_walls

HX, HY = 3.8, 2.3
"""Half extents of the room, m (the inner faces of the walls)."""


def wall_points(rng, n, axis, value, inward, thickness):
    """``n`` points 0.2-2.2 m high on the wall ``axis`` = ``value``, spread into the room (along ``inward``) by depth
    noise: half-normal with scale ``thickness``, m."""
    along = rng.uniform(-HY if axis == 0 else -HX, HY if axis == 0 else HX, n)
    depth = value + inward * np.abs(rng.normal(0.0, thickness, n))
    z = rng.uniform(0.2, 2.2, n)
    return np.column_stack([depth, along, z]) if axis == 0 else np.column_stack([along, depth, z])


def room_surface(seed=0):
    """Surface points of the room's four walls: -x and +x seen head-on (4000 points each, spread 10 cm deep: several
    planes of the 4 cm inlier distance), -y seen obliquely (2000, 1.5 cm), +y only at grazing angles (300, 1.5 cm)."""
    rng = np.random.default_rng(seed)
    return np.vstack([
        wall_points(rng, 4000, 0, -HX, +1, 0.1), wall_points(rng, 4000, 0, HX, -1, 0.1),
        wall_points(rng, 2000, 1, -HY, +1, 0.015), wall_points(rng, 300, 1, HY, -1, 0.015),
    ])


def matches(wall, axis, value):
    """Whether a found wall lies on the true inner face (within 0.15 m at both ends, 10 deg)."""
    ends = np.array([wall.p1, wall.p2])
    normal = np.zeros(2)
    normal[axis] = 1.0
    return abs(np.dot(wall.normal, normal)) > np.cos(np.radians(10)) and np.all(np.abs(ends[:, axis] - value) < 0.15)


def test_thick_walls_take_one_place_each_so_the_wall_seen_at_grazing_angles_is_found():
    """With the copies of the thick walls folded into them, the four places of four walls go to four walls: the +y
    wall (300 points) is found, and no wall is reported twice."""
    conf = replace(ObstaclesConfig(), wall_inlier_m=ObstaclesConfig().dense_wall_inlier_m)
    centers = np.column_stack([np.linspace(-2.0, 2.0, 20), np.full(20, -0.5), np.full(20, 1.4)])
    walls, _ = find_walls(room_surface(), centers, conf, merge_within_m=2 * conf.dense_wall_clearance_m)
    truth = [(0, -HX), (0, HX), (1, -HY), (1, HY)]
    assert [sum(matches(w, axis, value) for w in walls) for axis, value in truth] == [1, 1, 1, 1]
    assert len(walls) == 4

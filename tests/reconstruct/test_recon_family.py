"""The seeded family of test rooms and walks: deterministic, varied, physically sensible, and the marker in view."""

import numpy as np
import pytest

from reconstruct.synthetic import MARKER_PLACEMENTS, WALK_PATTERNS, RoomSpec, WalkSpec, body_path, family_case, issue_case, walk_poses
from teacher_drake.world.scene_geometry import footprint_polygon

SEEDS = range(8)


def test_same_seed_same_case_and_eight_seeds_cover_every_pattern_and_marker():
    assert family_case(3) == family_case(3)
    cases = [family_case(s) for s in SEEDS]
    assert {w.pattern for _, w in cases} == set(WALK_PATTERNS)
    assert {r.marker for r, _ in cases} == set(MARKER_PLACEMENTS)
    assert len({(round(r.half_x, 3), round(r.half_y, 3)) for r, _ in cases}) == 8
    assert len({w.num_frames for _, w in cases}) > 1 and any(r.floor_tile_m > 0 for r, _ in cases) and any(r.floor_tile_m == 0 for r, _ in cases)
    assert {ob.shape for r, _ in cases for ob in r.objects} == {"box", "cylinder", "prism"}


@pytest.mark.parametrize("seed", SEEDS)
def test_walk_stays_in_the_room_clear_of_obstacles_at_phone_height(seed):
    room, walk = family_case(seed)
    X = walk_poses(walk, room)
    assert X.shape == (walk.num_frames, 4, 4)
    R = X[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)
    p = X[:, :3, 3]
    assert (np.abs(p[:, 0]) < room.half_x - 0.3).all() and (np.abs(p[:, 1]) < room.half_y - 0.3).all()
    assert np.abs(p[:, 2] - walk.height_m).max() < 0.15
    # Image rows stay nearly level (small roll) and the phone looks down by about the tilt.
    assert np.degrees(np.arcsin(np.abs(R[:, 2, 0]))).max() < 6.0
    assert np.median(np.degrees(np.arcsin(-R[:, 2, 2]))) == pytest.approx(walk.tilt_deg, abs=3.0)
    # Neither the phone nor the body walks through an obstacle (0.3 m clearance).
    from shapely.geometry import Point, Polygon

    for ob in room.objects:
        poly = Polygon(footprint_polygon(ob))
        assert min(poly.distance(Point(*q)) for q in p[:, :2]) > 0.3, ob.name
    assert len(room.objects) >= 2


@pytest.mark.parametrize("pattern", WALK_PATTERNS)
def test_walk_patterns_have_their_shape(pattern):
    u = np.linspace(0, 1, 400, endpoint=pattern != "loop")
    xy, heading = body_path(pattern, 4.0, 3.0, u)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    turn = np.abs(np.angle(np.exp(1j * np.diff(heading))))
    assert step.max() < 0.2 and turn.max() < 0.2  # continuous
    total_turn = np.degrees(np.sum(np.angle(np.exp(1j * np.diff(heading)))))
    if pattern == "turn_on_spot":
        assert total_turn == pytest.approx(360, abs=1)
        assert np.sum(step < 1e-9) > 50  # standing while turning
    if pattern == "out_and_back":
        assert total_turn == pytest.approx(180, abs=1) and np.linalg.norm(xy[0] - xy[-1]) < 1e-6
    if pattern == "s_walk":
        # Back and forth (headings along +x and -x) while crossing the room in y.
        assert abs(total_turn) < 1 and np.cos(heading).max() > 0.99 and np.cos(heading).min() < -0.99 and np.ptp(xy[:, 1]) > 0.7 * 3.0


def test_floor_marker_is_in_view_of_the_walk():
    """The floor marker lies where the phone looks a fifth of the way along the walk: its centre projects inside the image."""
    for seed in SEEDS:
        room, walk = family_case(seed)
        if room.marker != "floor":
            continue
        X = walk_poses(walk, room)
        centre = np.array([*room.marker_xy, 0.0])
        in_view = 0
        for X_WC in X:
            p_C = X_WC[:3, :3].T @ (centre - X_WC[:3, 3])
            if p_C[2] > 0.3:
                u, v = 515 * p_C[:2] / p_C[2] + [320, 240]
                in_view += 0 < u < 640 and 0 < v < 480
        assert in_view >= 3, seed


def test_issue_room_is_the_reported_one():
    room, walk = issue_case()
    assert (2 * room.half_x, 2 * room.half_y) == (9.0, 6.5)
    assert len(room.objects) == 6 and {ob.shape for ob in room.objects} == {"box"}
    assert room.marker == "floor" and room.marker_size_m == 0.30
    assert (walk.pattern, walk.num_frames, walk.height_m) == ("s_walk", 240, 1.4)
    # "Different random textures on every surface": no repeating floor tiles or wallpaper (family room 1's, which the
    # room is drawn from, folded its SfM model by one wallpaper period in the issue-26 family run).
    assert (room.floor_tile_m, room.wall_tile_m) == (0.0, 0.0)


def test_bad_specs_are_refused(tmp_path):
    from reconstruct.synthetic import build_spec_room

    with pytest.raises(ValueError, match="walk pattern"):
        walk_poses(WalkSpec(pattern="zigzag"), RoomSpec())
    with pytest.raises(ValueError, match="marker placement"):
        build_spec_room(tmp_path, RoomSpec(marker="ceiling"))


@pytest.mark.expensive
def test_rendered_floor_marker_is_detected_where_it_projects(tmp_path):
    """One rendered frame of a family room: the floor marker is detected at the pixels where the truth projects it."""
    pytest.importorskip("pydrake")
    from dataclasses import replace

    from reconstruct.align import detect_marker_corners
    from reconstruct.synthetic import MARKER_DICT, MARKER_ID, build_spec_room
    from teacher_drake.world.render import SceneRenderer

    room, walk = family_case(1)
    X = walk_poses(walk, room)
    centre = np.array([*room.marker_xy, 0.002])
    # The frame that sees the marker largest (nearest, in view).
    best, best_d = None, np.inf
    for k, X_WC in enumerate(X):
        p_C = X_WC[:3, :3].T @ (centre - X_WC[:3, 3])
        u, v = 514.68 * p_C[:2] / max(p_C[2], 1e-9) + [320, 240]
        if p_C[2] > 0.5 and 60 < u < 580 and 60 < v < 420 and p_C[2] < best_d:
            best, best_d = k, p_C[2]
    scene, _ = build_spec_room(tmp_path, replace(room, objects=()))
    rgb = SceneRenderer(scene, tmp_path).render(X[best], 640, 480, np.radians(50.0))
    found = detect_marker_corners(rgb[:, :, ::-1].copy(), MARKER_DICT)
    assert MARKER_ID in found
    p_C = X[best][:3, :3].T @ (centre - X[best][:3, 3])
    expected = 0.5 * 480 / np.tan(np.radians(25)) * p_C[:2] / p_C[2] + [319.5, 239.5]
    np.testing.assert_allclose(found[MARKER_ID].mean(axis=0), expected, atol=3.0)


def test_the_circling_room_walks_round_every_obstacle_and_sees_it_from_every_side():
    """hard_case(4): 3 obstacles of different shapes and heights 1 m or more from the walls; the walk stays clear of
    them and of the walls, and sees each from 1-2 m in 10+ frames whose directions round it leave no gap over 60 deg."""
    from shapely.geometry import Point, Polygon

    from reconstruct.synthetic import HARD_CASES, hard_case

    assert HARD_CASES[4] == "circling" and hard_case(4) == hard_case(4)
    room, walk = hard_case(4)
    assert walk.pattern == "circling" and 96 <= walk.num_frames <= 120 and room.floor_tile_m == room.wall_tile_m == 0.0
    assert len({ob.shape for ob in room.objects}) == len(room.objects) == 3
    assert len({ob.height for ob in room.objects}) == 3 and all(0.5 <= ob.height <= 1.6 for ob in room.objects)
    X = walk_poses(walk, room)
    p = X[:, :3, 3]
    assert (np.abs(p[:, 0]) < room.half_x - 0.5).all() and (np.abs(p[:, 1]) < room.half_y - 0.5).all()
    body = body_of(X)
    focal = 0.5 * 480 / np.tan(np.radians(25.0))
    for ob in room.objects:
        poly = footprint_polygon(ob)
        assert (np.abs(poly) < [room.half_x - 1.0, room.half_y - 1.0]).all(), ob.name
        shape = Polygon(poly)
        assert min(shape.distance(Point(*q)) for q in np.vstack([p[:, :2], body])) > 0.5, ob.name
        centre = np.append(poly.mean(axis=0), 0.5 * ob.height)
        directions = []
        for X_WC in X:
            p_C = X_WC[:3, :3].T @ (centre - X_WC[:3, 3])
            distance = np.linalg.norm(X_WC[:2, 3] - centre[:2])
            if p_C[2] > 0.3 and np.all(np.abs(focal * p_C[:2] / p_C[2]) < [320, 240]) and 1.0 <= distance <= 2.0:
                directions.append(np.degrees(np.arctan2(*(X_WC[:2, 3] - centre[:2])[::-1])))
        assert len(directions) >= 10, ob.name
        angles = np.sort(directions)
        assert np.max(np.diff(np.append(angles, angles[0] + 360.0))) < 60.0, ob.name


def body_of(X_WC):
    """(N, 2) body positions under phone poses X_WC (N, 4, 4): HAND_FORWARD_M behind the phone along its heading."""
    from reconstruct.synthetic import HAND_FORWARD_M

    forward = X_WC[:, :2, 2] / np.linalg.norm(X_WC[:, :2, 2], axis=1, keepdims=True)
    return X_WC[:, :2, 3] - HAND_FORWARD_M * forward


def test_a_circling_walk_is_continuous_and_turns_once_round_each_circle():
    """Two circles of radius 1.5 m, 4 m apart: the walk is continuous in place and heading, looks at the circle's
    centre while on it, and turns 720 deg in all (a whole turn round each, along the tangent between them not at all)."""
    from reconstruct.synthetic import circling_path

    orbits = ((0.0, 0.0, 1.5), (4.0, 0.0, 1.5))
    u = np.linspace(0, 1, 800)
    xy, heading = circling_path(orbits, u)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    turn = np.angle(np.exp(1j * np.diff(heading)))
    assert step.max() < 0.1 and np.abs(turn).max() < 0.1
    assert np.degrees(turn.sum()) == pytest.approx(720, abs=1)
    on_first = np.abs(np.linalg.norm(xy, axis=1) - 1.5) < 1e-9
    look = np.column_stack([np.cos(heading), np.sin(heading)])
    np.testing.assert_allclose(np.sum(look[on_first] * -xy[on_first] / 1.5, axis=1), 1.0, atol=1e-9)
    # The walk between the circles runs along their tangent below them (y = -1.5), clear of both.
    between = (xy[:, 0] > 0.5) & (xy[:, 0] < 3.5) & (np.linalg.norm(xy, axis=1) > 1.5 + 1e-6) & (np.linalg.norm(xy - [4.0, 0.0], axis=1) > 1.5 + 1e-6)
    assert between.any() and np.allclose(xy[between, 1], -1.5)

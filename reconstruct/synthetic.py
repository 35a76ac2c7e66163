"""Seeded, textured test rooms and phone-like videos of them, for round trips and benchmarks.

A room (walls as thin textured boxes, a textured floor, box / cylinder / prism
obstacles, an ArUco marker on a wall, on the floor or none, shown as a textured
mesh quad) is written as a scene folder and rendered with
``teacher_drake.world.render.SceneRenderer`` along a walk: a loop looking across the
room, an S-walk looking ahead, straight out and back with a turn at the far
end, or a walk with one full turn on the spot. The truth (scene, X_WC per
frame, marker size) comes back with the video.

:class:`RoomSpec` and :class:`WalkSpec` describe one case; :func:`family_case`
draws a seeded one from the family (size, textures, obstacles, marker, camera
height and tilt, walk pattern, frame rate); :func:`render_case` renders it.
:func:`render_video` is the original test room and loop (the CI round trip).
:func:`phone_case` films a family room the way a phone does (:class:`PhoneSpec`: 30 fps, the walk in real time
and repeated, there and back with turns on the spot, smooth sway and hand shake, motion blur, auto-exposure steps,
a breathing focal length); :func:`render_phone` renders it.
Frames: W (metres, z up, floor at z = 0); C OpenCV (+z forward, +x right, +y down).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from teacher_drake.world.scene import Floor, Light, Lighting, Obstacle, Scene, save_scene

MARKER_ID = 7
MARKER_DICT = "DICT_4X4_50"
WALK_PATTERNS = ("loop", "s_walk", "out_and_back", "turn_on_spot")
MARKER_PLACEMENTS = ("wall", "floor", "none")
WALL_T = 0.1
"""Wall thickness, m."""
HAND_FORWARD_M = 0.3
"""The phone is held this far in front of the body's vertical axis, m (a turn on the spot moves it on a circle)."""

DEFAULT_OBJECTS = (
    Obstacle(name="box_a", shape="box", height=0.8, center=(0.55, 0.35), size=(0.6, 0.4), yaw=0.4),
    Obstacle(name="box_b", shape="box", height=0.5, center=(-0.6, -0.3), size=(0.5, 0.5), yaw=-0.2),
    Obstacle(name="drum", shape="cylinder", height=1.0, center=(-0.35, 0.6), radius=0.2),
)


@dataclass(frozen=True)
class RoomSpec:
    """A test room: its size, obstacles, marker and textures. The defaults are the original 6 m x 5 m room."""

    seed: int = 0
    """Texture seed."""
    half_x: float = 3.0
    half_y: float = 2.5
    """Half extents of the floor inside the walls, m."""
    wall_height: float = 2.4
    objects: tuple[Obstacle, ...] = DEFAULT_OBJECTS
    """Free-standing obstacles (untextured: textures are drawn from ``seed``)."""
    marker: str = "wall"
    """'wall' (on the +x wall), 'floor' (lying at ``marker_xy``) or 'none'."""
    marker_size_m: float = 0.4
    """Side of the marker's black square, m."""
    marker_xy: tuple[float, float] = (0.0, -0.8)
    """Floor marker: centre (x, y) in W, m. Wall marker: y along the +x wall (x ignored), m."""
    texture_contrast: float = 1.0
    """Amplitude of the texture's shading (1: the original; lower: flatter, fewer features)."""
    floor_tile_m: float = 0.0
    """Floor texture tile edge, m (0: one tile over the whole floor; smaller: a repeating floor, like tiles or carpet)."""
    wall_tile_m: float = 0.0
    """Wall texture tile edge, m (0: one tile over the whole wall; smaller: repeating wallpaper)."""


@dataclass(frozen=True)
class WalkSpec:
    """A walk through a room with the phone (see :func:`body_path` and :func:`walk_poses`)."""

    pattern: str = "loop"
    """One of WALK_PATTERNS."""
    num_frames: int = 48
    """Frames rendered (the video's length is num_frames / fps)."""
    fps: float = 10.0
    height_m: float = 1.4
    """Phone height above the floor, m."""
    tilt_deg: float = 20.0
    """Phone pitched down by this much, deg."""
    seed: int = 0
    """Jitter seed."""
    orbits: tuple[tuple[float, float, float], ...] = ()
    """Pattern 'circling' only: the circles walked, in order, each (x, y, radius) of the body in W, m (:func:`circling_path`)."""


@dataclass(frozen=True)
class SyntheticVideo:
    """A rendered test video and the truth behind it."""

    video: Path
    scene_dir: Path
    scene: Scene
    X_WC: np.ndarray
    """(N, 4, 4) pose of the camera in W for decoded frame n, m."""
    marker_size_m: float
    """Marker side, m (0 when the room has none)."""
    objects: tuple[str, ...]
    """Names of the free-standing obstacles (not walls, not the marker)."""
    fov_y_deg: float = 50.0
    width: int = 640
    height: int = 480
    meta: dict = field(default_factory=dict)
    """What the case is (room and walk parameters), for benchmark tables."""
    focal_scale: np.ndarray | None = None
    """(N,) focal length of decoded frame n over ``focal_px`` (a phone's breathing focus; None: 1 throughout)."""

    @property
    def focal_px(self) -> float:
        """True focal length of the rendering camera, px."""
        return 0.5 * self.height / np.tan(0.5 * np.radians(self.fov_y_deg))


def _noise_texture(rng: np.random.Generator, color: tuple[float, float, float], size: int, contrast: float = 1.0) -> np.ndarray:
    """Blotchy multi-scale noise under random discs and squares of 3-24 texels: sharp blobs and
    corners at every scale (plenty of SIFT features) and nothing repeats. RGB uint8, (size, size, 3)."""
    img = np.zeros((size, size), np.float32)
    for blob_px, weight in ((256, 1.0), (64, 0.6), (16, 0.4)):
        cells = max(2, size // blob_px)
        lattice = rng.random((cells, cells)).astype(np.float32)
        img += weight * cv2.resize(lattice, (size, size), interpolation=cv2.INTER_CUBIC)
    img = (img - img.min()) / (np.ptp(img) + 1e-9)
    for _ in range(size * size // 300):
        x, y = (int(v) for v in rng.integers(0, size, 2))
        r = int(rng.integers(3, 13))
        value = float(rng.random())
        if rng.random() < 0.5:
            cv2.circle(img, (x, y), r, value, -1, lineType=cv2.LINE_AA)
        else:
            cv2.rectangle(img, (x - r, y - r), (x + r, y + r), value, -1)
    if contrast != 1.0:  # (at contrast 1 the arithmetic is left as it was, so the original room stays bit for bit)
        img = 0.5 + contrast * (img - 0.5)
    shade = 0.35 + 1.0 * img[:, :, None]
    return np.clip(np.asarray(color)[None, None, :] * shade * 255, 0, 255).astype(np.uint8)


def _write_png(path: Path, rgb: np.ndarray) -> str:
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return path.name


def _marker_mesh(folder: Path, corners_W: np.ndarray, image_rgb: np.ndarray) -> str:
    """Textured quad OBJ through ``corners_W`` (4, 3: top-left, top-right, bottom-right, bottom-left, seen from the front)."""
    texture = _write_png(folder / "marker.png", image_rgb)
    (folder / "marker.mtl").write_text(f"newmtl marker\nKd 1 1 1\nKa 0 0 0\nKs 0 0 0\nillum 1\nmap_Kd {texture}\n")
    tl, tr, br, bl = corners_W
    normal = np.cross(tr - tl, bl - tl)
    normal /= -np.linalg.norm(normal)
    lines = ["mtllib marker.mtl", "usemtl marker"]
    lines += [f"v {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}" for p in (bl, br, tr, tl)]
    lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1"]
    lines += ["vn {:.6f} {:.6f} {:.6f}".format(*normal)]
    lines += ["f 1/1/1 2/2/1 3/3/1", "f 1/1/1 3/3/1 4/4/1"]
    (folder / "marker.obj").write_text("\n".join(lines) + "\n")
    return "marker.obj"


def build_room(folder: Path, seed: int = 0, marker_size_m: float = 0.4) -> tuple[Scene, tuple[str, ...]]:
    """Write the original 6 m x 5 m test room (marker on the +x wall) into ``folder``; see :func:`build_spec_room`."""
    return build_spec_room(folder, RoomSpec(seed=seed, marker_size_m=marker_size_m))


def build_spec_room(folder: Path, room: RoomSpec) -> tuple[Scene, tuple[str, ...]]:
    """Write the scene of ``room`` into ``folder``; returns it and the free-standing obstacle names.

    Walls are 0.1 m thick boxes ``wall_height`` high just outside the boundary.
    The ArUco marker (``MARKER_DICT`` id ``MARKER_ID``, a ``marker_size_m`` black
    square plus a white border of one module) hangs on the +x wall with its
    centre 1.2 m high, or lies on the floor, or is absent.
    """
    if room.marker not in MARKER_PLACEMENTS:
        raise ValueError(f"marker placement {room.marker!r}: use one of {MARKER_PLACEMENTS}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(room.seed)
    hx, hy, wall_h, t = room.half_x, room.half_y, room.wall_height, WALL_T
    obstacles = []
    walls = {
        "wall_px": ((hx + t / 2, 0.0), (t, 2 * hy + 2 * t)),
        "wall_nx": ((-hx - t / 2, 0.0), (t, 2 * hy + 2 * t)),
        "wall_py": ((0.0, hy + t / 2), (2 * hx, t)),
        "wall_ny": ((0.0, -hy - t / 2), (2 * hx, t)),
    }
    span = 2 * max(hx, hy) + 2 * t
    for name, (center, size) in walls.items():
        color = tuple(rng.uniform(0.4, 0.9, 3))
        # One texture tile spans the whole wall: a repeating pattern would make false matches.
        tex = _write_png(folder / f"{name}.png", _noise_texture(rng, color, 1024, room.texture_contrast))
        obstacles.append(Obstacle(name=name, shape="box", height=wall_h, center=center, size=size, texture=tex, texture_size_m=room.wall_tile_m or span))
    for ob in room.objects:
        tex = _write_png(folder / f"{ob.name}.png", _noise_texture(rng, tuple(rng.uniform(0.3, 0.9, 3)), 512, room.texture_contrast))
        obstacles.append(Obstacle(**{**ob.__dict__, "texture": tex, "texture_size_m": 2.0}))
    if room.marker != "none":
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, MARKER_DICT))
        modules = 6  # 4x4 bits plus the black border; the white margin adds one module a side
        image = cv2.aruco.generateImageMarker(dictionary, MARKER_ID, 40 * modules)
        image = cv2.cvtColor(cv2.copyMakeBorder(image, 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255), cv2.COLOR_GRAY2RGB)
        h = room.marker_size_m * (modules + 2) / modules / 2
        if room.marker == "wall":
            # A quad 5 mm in front of the +x wall's inner face, facing -x; seen from inside, +y is to the left.
            x, yc, zc = hx - 0.005, room.marker_xy[1], 1.2
            corners = np.array([[x, yc + h, zc + h], [x, yc - h, zc + h], [x, yc - h, zc - h], [x, yc + h, zc - h]])
            mesh = _marker_mesh(folder, corners, image)
            obstacles.append(Obstacle(name="marker", shape="box", height=zc + h, center=(hx + 0.02, yc), size=(0.02, 2 * h), mesh=mesh))
        else:
            (xc, yc), z = room.marker_xy, 0.002
            # Lying face up; its top edge points to +x.
            corners = np.array([[xc + h, yc + h, z], [xc + h, yc - h, z], [xc - h, yc - h, z], [xc - h, yc + h, z]])
            mesh = _marker_mesh(folder, corners, image)
            obstacles.append(Obstacle(name="marker", shape="box", height=2 * z, center=(xc, yc), size=(2 * h, 2 * h), mesh=mesh))
    floor_tex = _write_png(folder / "floor.png", _noise_texture(rng, (0.75, 0.7, 0.6), 2048, room.texture_contrast))
    scene = Scene(
        name=f"test_room_{room.seed}",
        boundary=((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)),
        obstacles=tuple(obstacles),
        floor=Floor(color=(0.8, 0.8, 0.8), texture=floor_tex, texture_size_m=room.floor_tile_m or 2 * hx),
        lighting=Lighting(
            # Lights from four sides and above, so every face is lit (no black sides) and
            # shading does not change with the viewpoint (no headlight).
            lights=tuple(Light(direction=d, intensity=i) for d, i in (((1, 0.3, -0.6), 0.5), ((-1, -0.3, -0.6), 0.5), ((0.3, -1, -0.6), 0.5), ((-0.3, 1, -0.6), 0.5), ((0, 0, -1), 0.6))),
            background=(0.8, 0.85, 0.9),
            headlight=0.0,
        ),
        description="Seeded round-trip test room for reconstruct/.",
    )
    save_scene(scene, folder)
    return scene, tuple(ob.name for ob in room.objects)


def walking_loop(num_frames: int, seed: int = 0, height_m: float = 1.4) -> np.ndarray:
    """(N, 4, 4) X_WC along an elliptical walk (radii 2.2 m x 1.8 m) at phone height, looking across the room.

    The camera looks at a point 0.9 m past the room centre at 0.5 m height, so
    every frame sees floor, obstacles and the far walls; a little seeded jitter
    in height and aim makes it phone-like.
    """
    from teacher_drake.world.render import look_at

    rng = np.random.default_rng(seed)
    poses = []
    for k, a in enumerate(np.linspace(0.0, 2 * np.pi, num_frames, endpoint=False)):
        p = np.array([2.2 * np.cos(a), 1.8 * np.sin(a), height_m + 0.03 * rng.standard_normal()])
        target = np.array([-0.9 * np.cos(a + 0.5), -0.9 * np.sin(a + 0.5), 0.5]) + 0.05 * rng.standard_normal(3)
        poses.append(look_at(p, target))
    return np.array(poses)


def phone_pose(p_WC: np.ndarray, heading: float, tilt_rad: float, roll_rad: float = 0.0) -> np.ndarray:
    """4x4 X_WC of a phone at ``p_WC`` (m) looking along ``heading`` (rad from +x_W), pitched down ``tilt_rad``, rolled ``roll_rad``."""
    forward = np.array([np.cos(heading), np.sin(heading), 0.0])
    z = np.cos(tilt_rad) * forward - np.sin(tilt_rad) * np.array([0.0, 0.0, 1.0])
    x = np.array([np.sin(heading), -np.cos(heading), 0.0])
    y = np.cross(z, x)
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([c * x + s * y, -s * x + c * y, z])
    X[:3, 3] = p_WC
    return X


def _segments_path(segments: list[tuple], speed_mps: float, turn_rad_s: float, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body position (N, 2) and heading (N,) at phase ``u`` in [0, 1] along segments walked at constant speed.

    Segments: ('line', p0, p1) walked looking ahead, or ('line', p0, p1, heading) looking along ``heading`` the whole
    way; ('arc', centre, radius, a0, sweep) walked looking along the tangent; ('orbit', centre,
    radius, a0, sweep) walked looking at the centre; ('spin', p, heading0, sweep) turned on the spot.
    """
    durations = []
    for seg in segments:
        if seg[0] == "line":
            durations.append(np.linalg.norm(np.subtract(seg[2], seg[1])) / speed_mps)
        elif seg[0] in ("arc", "orbit"):
            durations.append(abs(seg[2] * seg[4]) / speed_mps)
        else:
            durations.append(abs(seg[3]) / turn_rad_s)
    ends = np.cumsum(durations)
    p, heading = np.zeros((len(u), 2)), np.zeros(len(u))
    for i, t in enumerate(u * ends[-1]):
        k = int(min(np.searchsorted(ends, t), len(segments) - 1))
        f = float(np.clip((t - (ends[k] - durations[k])) / durations[k], 0.0, 1.0))
        seg = segments[k]
        if seg[0] == "line":
            a, b = np.asarray(seg[1], float), np.asarray(seg[2], float)
            p[i] = a + f * (b - a)
            heading[i] = seg[3] if len(seg) == 4 else np.arctan2(b[1] - a[1], b[0] - a[0])
        elif seg[0] in ("arc", "orbit"):
            _, c, r, a0, sweep = seg
            a = a0 + f * sweep
            look = np.pi if seg[0] == "orbit" else np.sign(sweep) * np.pi / 2
            p[i], heading[i] = np.asarray(c) + r * np.array([np.cos(a), np.sin(a)]), a + look
        else:
            _, q, h0, sweep = seg
            p[i], heading[i] = q, h0 + f * sweep
    return p, heading


def body_path(pattern: str, hx: float, hy: float, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body position (N, 2, m) and viewing heading (N, rad) at walk phase ``u`` in [0, 1] in a room of half extents hx, hy (m).

    loop: an ellipse, looking across the room (the original test walk, scaled);
    s_walk: three legs along x joined by half circles, looking ahead;
    out_and_back: along x, a 180 deg turn on the spot, back; turn_on_spot: along x with one 360 deg turn half way.
    """
    if pattern == "loop":
        a = 2 * np.pi * u
        p = np.column_stack([0.73 * hx * np.cos(a), 0.72 * hy * np.sin(a)])
        d = -0.3 * np.column_stack([hx * np.cos(a + 0.5), hy * np.sin(a + 0.5)]) - p
        return p, np.arctan2(d[:, 1], d[:, 0])
    lx, y0 = 0.55 * hx, -0.2 * hy
    if pattern == "s_walk":
        r = 0.2 * hy
        segments = [
            ("line", (-lx, -2 * r), (lx, -2 * r)), ("arc", (lx, -r), r, -np.pi / 2, np.pi),
            ("line", (lx, 0.0), (-lx, 0.0)), ("arc", (-lx, r), r, -np.pi / 2, -np.pi),
            ("line", (-lx, 2 * r), (lx, 2 * r)),
        ]
    elif pattern == "out_and_back":
        segments = [("line", (-lx, y0), (lx, y0)), ("spin", (lx, y0), 0.0, np.pi), ("line", (lx, y0), (-lx, y0))]
    elif pattern == "turn_on_spot":
        segments = [("line", (-lx, y0), (0.0, y0)), ("spin", (0.0, y0), 0.0, 2 * np.pi), ("line", (0.0, y0), (lx, y0))]
    else:
        raise ValueError(f"walk pattern {pattern!r}: use one of {WALK_PATTERNS}")
    return _segments_path(segments, 0.5, 0.8, u)


def circling_path(orbits: tuple[tuple[float, float, float], ...], u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body position (N, 2, m) and viewing heading (N, rad) at walk phase ``u`` in [0, 1] of a walk round each of
    ``orbits`` ((x, y, radius) of the body in W, m) in turn, counter-clockwise, looking at its centre.

    From one circle to the next the walk follows their outer tangent on the right of the way (so it cuts through
    neither circle) with the heading it had where it left the circle (the phone keeps facing the obstacles, no turn
    on the spot). Each circle is walked from where the walk joins it to where it leaves, counter-clockwise, at least
    half a turn (a whole turn more when the two points are closer than that); the first and the last a whole turn.
    The walks to and from a circle see its obstacle from the side the circle leaves out.
    """
    centres = np.array([o[:2] for o in orbits], float)
    radii = np.array([o[2] for o in orbits], float)
    # Angle (from each circle's centre) of the tangent points between circle k and k + 1: n . (c1 - c0) = r0 - r1.
    leave = []
    for k in range(len(orbits) - 1):
        d = centres[k + 1] - centres[k]
        leave.append(float(np.arctan2(d[1], d[0]) - np.arccos(np.clip((radii[k] - radii[k + 1]) / np.linalg.norm(d), -1.0, 1.0))))
    segments: list[tuple] = []
    for k in range(len(orbits)):
        enter = leave[k - 1] if k > 0 else leave[0] if leave else -np.pi / 2
        exit_ = leave[k] if k < len(leave) else enter
        sweep = float(np.mod(exit_ - enter, 2 * np.pi))
        if sweep < np.pi:
            sweep += 2 * np.pi
        if k > 0:
            a = leave[k - 1]
            n = np.array([np.cos(a), np.sin(a)])
            segments.append(("line", tuple(centres[k - 1] + radii[k - 1] * n), tuple(centres[k] + radii[k] * n), a + np.pi))
        segments.append(("orbit", tuple(centres[k]), float(radii[k]), enter, sweep))
    return _segments_path(segments, 0.5, 0.8, u)


def walk_poses(walk: WalkSpec, room: RoomSpec) -> np.ndarray:
    """(N, 4, 4) X_WC of the phone along ``walk`` in ``room``: held HAND_FORWARD_M ahead of the body, with seeded jitter
    (height 3 cm, heading 2 deg, tilt 2 deg, roll 1.5 deg) like a hand-held phone."""
    rng = np.random.default_rng(walk.seed)
    u = np.arange(walk.num_frames) / (walk.num_frames if walk.pattern == "loop" else walk.num_frames - 1)
    body, heading = circling_path(walk.orbits, u) if walk.pattern == "circling" else body_path(walk.pattern, room.half_x, room.half_y, u)
    heading = heading + np.radians(2.0) * rng.standard_normal(len(u))
    poses = []
    for (x, y), h in zip(body, heading):
        p = np.array([x + HAND_FORWARD_M * np.cos(h), y + HAND_FORWARD_M * np.sin(h), walk.height_m + 0.03 * rng.standard_normal()])
        poses.append(phone_pose(p, h, np.radians(walk.tilt_deg + 2.0 * rng.standard_normal()), np.radians(1.5 * rng.standard_normal())))
    return np.array(poses)


def _clear_of(xy: np.ndarray, radius: float, path_xy: np.ndarray, placed: list[tuple[np.ndarray, float]], margin: float) -> bool:
    if np.min(np.linalg.norm(path_xy - xy, axis=1)) < radius + margin:
        return False
    return all(np.linalg.norm(xy - c) >= radius + r + 0.3 for c, r in placed)


def family_case(seed: int) -> tuple[RoomSpec, WalkSpec]:
    """A seeded room and walk of the test family.

    The walk pattern cycles with the seed (loop, s_walk, out_and_back, turn_on_spot)
    and so does the marker (wall, floor, none); the rest is drawn from ``seed``:
    floor 5-9 m x 4-6.6 m, walls 2.3-2.8 m, texture contrast 0.6-1, in half the rooms
    textures repeating every 1-2.5 m on floor and walls (tiles, wallpaper), 2-6 obstacles
    (boxes, cylinders, prisms; 0.3-0.9 m wide, 0.4-1.3 m high) clear of the walk,
    a 0.25-0.4 m marker, phone 1.2-1.6 m high tilted 10-35 deg down, and the
    same walk filmed at 10, 15 or 20 fps (48, 72 or 96 frames).
    """
    rng = np.random.default_rng(10_000 + seed)
    pattern = WALK_PATTERNS[seed % len(WALK_PATTERNS)]
    marker = MARKER_PLACEMENTS[seed % len(MARKER_PLACEMENTS)]
    hx, hy = float(rng.uniform(2.5, 4.5)), float(rng.uniform(2.0, 3.3))
    num_frames = int(rng.choice([48, 72, 96]))
    walk = WalkSpec(pattern=pattern, num_frames=num_frames, fps=10.0 * num_frames / 48,
                    height_m=float(rng.uniform(1.2, 1.6)), tilt_deg=float(rng.uniform(10.0, 35.0)), seed=seed)
    repeats = bool(rng.random() < 0.5)
    room = RoomSpec(seed=seed, half_x=hx, half_y=hy, wall_height=float(rng.uniform(2.3, 2.8)), objects=(), marker=marker,
                    marker_size_m=float(rng.uniform(0.25, 0.4)), texture_contrast=float(rng.uniform(0.6, 1.0)),
                    floor_tile_m=float(rng.uniform(1.0, 2.5)) if repeats else 0.0, wall_tile_m=float(rng.uniform(1.0, 2.5)) if repeats else 0.0)
    X_WC = walk_poses(walk, room)
    path = np.vstack([X_WC[:, :2, 3], body_path(pattern, hx, hy, np.linspace(0, 1, 200))[0]])
    placed: list[tuple[np.ndarray, float]] = []
    if marker == "floor":
        # In view early in the walk: 1.6 m ahead of the phone a fifth of the way along.
        k = len(X_WC) // 5
        ahead = X_WC[k, :2, 2] / np.linalg.norm(X_WC[k, :2, 2])
        xy = np.clip(X_WC[k, :2, 3] + 1.6 * ahead, [-hx + 0.5, -hy + 0.5], [hx - 0.5, hy - 0.5])
        room = replace(room, marker_xy=(float(xy[0]), float(xy[1])))
        placed.append((xy, room.marker_size_m))
    elif marker == "wall":
        room = replace(room, marker_xy=(0.0, float(rng.uniform(-0.5, 0.5) * hy)))
    objects = []
    for k in range(int(rng.integers(2, 7))):
        for _ in range(200):
            shape = str(rng.choice(["box", "cylinder", "prism"]))
            width = float(rng.uniform(0.3, 0.9))
            xy = rng.uniform([-hx + 0.4, -hy + 0.4], [hx - 0.4, hy - 0.4])
            if _clear_of(xy, width / 2 * 1.42, path, placed, 0.45):
                break
        else:
            continue
        height = float(rng.uniform(0.4, 1.3))
        center = (float(xy[0]), float(xy[1]))
        if shape == "box":
            ob = Obstacle(name=f"ob{k}", shape="box", height=height, center=center, size=(width, float(rng.uniform(0.3, 1.0)) * width), yaw=float(rng.uniform(-np.pi, np.pi)))
        elif shape == "cylinder":
            ob = Obstacle(name=f"ob{k}", shape="cylinder", height=height, center=center, radius=width / 2)
        else:
            angles = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(5, 8))))
            angles = np.linspace(0, 2 * np.pi, len(angles), endpoint=False) + 0.3 * (angles - angles.mean()) / len(angles)
            radii = width / 2 * rng.uniform(0.8, 1.0, len(angles))
            ob = Obstacle(name=f"ob{k}", shape="prism", height=height, vertices=tuple((float(xy[0] + r * np.cos(a)), float(xy[1] + r * np.sin(a))) for r, a in zip(radii, angles)))
        placed.append((xy, width / 2 * 1.42))
        objects.append(ob)
    return replace(room, objects=tuple(objects)), walk


def issue_case() -> tuple[RoomSpec, WalkSpec]:
    """The room of issue 15: 9 x 6.5 m, six boxes, different random textures on every surface (none repeats), a 0.30 m
    marker on the floor, phone at 1.4 m on an S-walk, 240 frames.

    The textures' seed, contrast and the walk's jitter come from family room 1, but not its repeating floor tiles and
    wallpaper: with its 2.39 m wallpaper the first leg of the S-walk was mapped one wallpaper period to the side
    (88 cm median camera error in the issue-26 family run), a failure of the repeating-texture rooms, not of the issue's room.
    """
    room, walk = family_case(1)
    boxes = []
    rng = np.random.default_rng(15)
    room = replace(room, half_x=4.5, half_y=3.25, marker="floor", marker_size_m=0.30, floor_tile_m=0.0, wall_tile_m=0.0)
    walk = replace(walk, pattern="s_walk", num_frames=240, height_m=1.4, tilt_deg=20.0, fps=30.0)
    X_WC = walk_poses(walk, room)
    path = X_WC[:, :2, 3]
    k = len(X_WC) // 5
    xy = X_WC[k, :2, 3] + 1.6 * X_WC[k, :2, 2] / np.linalg.norm(X_WC[k, :2, 2])
    placed = [(xy, 0.3)]
    while len(boxes) < 6:
        c = rng.uniform([-3.9, -2.7], [3.9, 2.7])
        w = float(rng.uniform(0.4, 0.9))
        if _clear_of(c, w * 0.71, path, placed, 0.5):
            placed.append((c, w * 0.71))
            boxes.append(Obstacle(name=f"box{len(boxes)}", shape="box", height=float(rng.uniform(0.5, 1.2)), center=(float(c[0]), float(c[1])),
                                  size=(w, float(rng.uniform(0.4, 0.9))), yaw=float(rng.uniform(-np.pi, np.pi))))
    return replace(room, objects=tuple(boxes), marker_xy=(float(xy[0]), float(xy[1]))), walk


HARD_CASES = ("tall_thin", "near_walls", "never_behind", "issue_room", "circling")
"""The hard rooms of issue 26 (:func:`hard_case`), by index."""
SHELF = dict(shape="box", height=1.6, size=(1.6, 0.45))
"""The issue's 1.6 m tall, 1.6 x 0.45 m shelf."""


def _place(ob: Obstacle, candidates: np.ndarray, path_xy: np.ndarray, placed: list, room: RoomSpec, margin: float = 0.4) -> Obstacle:
    """``ob`` moved to the first candidate centre (K, 2) where it stays inside the room and clear of the walk and of ``placed``."""
    from teacher_drake.world.scene_geometry import footprint_polygon

    for c in candidates:
        moved = replace(ob, center=(float(c[0]), float(c[1])))
        poly = footprint_polygon(moved)
        radius = float(np.max(np.linalg.norm(poly - c, axis=1)))
        inside = np.all(np.abs(poly[:, 0]) < room.half_x - 0.05) and np.all(np.abs(poly[:, 1]) < room.half_y - 0.05)
        if inside and _clear_of(np.asarray(c), radius, path_xy, placed, margin):
            placed.append((np.asarray(c), radius))
            return moved
    raise ValueError(f"hard_case: no room for {ob.name}")


def hard_case(index: int) -> tuple[RoomSpec, WalkSpec]:
    """One of the HARD_CASES rooms: what sparse footprints got wrong in issue 26, each in a family room whose walk
    registers (rooms 8, 4 and 2 of the family; the issue's room), with its obstacles replaced.

    0 tall_thin (family room 8, loop, no marker): the 1.6 m tall 1.6 x 0.45 m shelf, a 0.16 m wide pole, a 1.9 m column, a low wide box;
    1 near_walls (family room 4, loop): the shelf, a drum, a box and a tall box 0.15-0.25 m from the walls;
    2 never_behind (family room 2, out and back): the shelf, a box and a drum on one side of the walk, which never
      passes behind them;
    3 issue_room: the issue's own 9 x 6.5 m room (:func:`issue_case`), six boxes, S-walk, 240 frames (the shelf is
      tested in rooms 0-2);
    4 circling (:func:`circling_case`): three obstacles, each walked round at 1.3-1.5 m, 120 frames (all kept).
    """
    name = HARD_CASES[index]
    rng = np.random.default_rng(26_000 + index)
    if name == "issue_room":
        return issue_case()  # the room of the issue, as it is: 240 frames, the pipeline keeps 120
    if name == "circling":
        return circling_case(rng)
    room, walk = family_case({"tall_thin": 8, "near_walls": 4, "never_behind": 2}[name])
    X = walk_poses(walk, room)
    path = np.vstack([X[:, :2, 3], body_path(walk.pattern, room.half_x, room.half_y, np.linspace(0, 1, 200))[0]])
    hx, hy = room.half_x, room.half_y
    placed: list = [(np.asarray(room.marker_xy), room.marker_size_m)] if room.marker == "floor" else []
    grid = rng.permutation(np.stack(np.meshgrid(np.linspace(-hx + 0.5, hx - 0.5, 25), np.linspace(-hy + 0.5, hy - 0.5, 19)), -1).reshape(-1, 2))
    if name == "tall_thin":
        specs = [Obstacle(name="shelf", yaw=0.3, **SHELF), Obstacle(name="pole", shape="cylinder", height=1.5, radius=0.08),
                 Obstacle(name="column", shape="box", height=1.9, size=(0.3, 0.3), yaw=0.5),
                 Obstacle(name="low_box", shape="box", height=0.45, size=(0.9, 0.6), yaw=-0.3)]
        objects = [_place(ob, grid, path, placed, room) for ob in specs]
    elif name == "near_walls":
        # Along each wall, this far from it (gap between the wall and the obstacle's back), m.
        specs = [(Obstacle(name="shelf", yaw=0.0, **SHELF), "py", 0.2), (Obstacle(name="drum", shape="cylinder", height=1.0, radius=0.3), "px", 0.25),
                 (Obstacle(name="box", shape="box", height=0.8, size=(0.8, 0.5), yaw=0.0), "ny", 0.2),
                 (Obstacle(name="tall_box", shape="box", height=1.3, size=(0.5, 0.6), yaw=0.0), "nx", 0.15)]
        objects = []
        along = np.linspace(-1, 1, 41)
        for ob, wall, gap in specs:
            half = (ob.radius, ob.radius) if ob.shape == "cylinder" else (ob.size[0] / 2, ob.size[1] / 2)
            if wall in ("py", "ny"):
                y = (hy - gap - half[1]) * (1 if wall == "py" else -1)
                cands = np.column_stack([along * (hx - half[0] - 0.1), np.full(len(along), y)])
            else:
                x = (hx - gap - half[0]) * (1 if wall == "px" else -1)
                cands = np.column_stack([np.full(len(along), x), along * (hy - half[1] - 0.1)])
            objects.append(_place(ob, cands[np.argsort(np.abs(along))[::-1]], path, placed, room, margin=0.3))
    else:  # never_behind: all beyond the walk on one side (+y), long faces towards it
        y_walk = float(np.max(X[:, 1, 3]))
        specs = [Obstacle(name="shelf", yaw=0.0, **SHELF), Obstacle(name="box", shape="box", height=0.9, size=(0.7, 0.5), yaw=0.3),
                 Obstacle(name="drum", shape="cylinder", height=1.1, radius=0.3)]
        cands = grid[(grid[:, 1] > y_walk + 0.9) & (grid[:, 1] < y_walk + 1.6)]
        objects = [_place(ob, cands, path, placed, room) for ob in specs]
    return replace(room, objects=tuple(objects)), walk


CIRCLED = (
    (Obstacle(name="shelf", shape="box", height=1.5, size=(1.1, 0.45)), 1.8),
    (Obstacle(name="drum", shape="cylinder", height=1.0, radius=0.3), 1.6),
    (Obstacle(name="crate", shape="prism", height=0.6, vertices=tuple((0.35 * np.cos(a), 0.35 * np.sin(a)) for a in np.arange(5) * 2 * np.pi / 5 + 0.3)), 1.8),
)
"""The obstacles of the circling room (prism vertices about its centre, m) and the radius of the body's circle round each, m."""
CIRCLED_AT = np.array([[-2.4, -0.9], [0.0, 0.9], [2.4, -0.9]])
"""Where the CIRCLED obstacles stand before the seeded jitter (m): 3 m apart, so no circle comes within 0.5 m of another obstacle."""


def circling_case(rng: np.random.Generator, num_frames: int = 120) -> tuple[RoomSpec, WalkSpec]:
    """A room whose walk goes round each obstacle (:func:`circling_path`), so each is seen from every side at 1-2 m.

    Family room 0's textures (none repeating) and wall marker in a 10 x 7 m room; the CIRCLED obstacles (a 1.5 m
    box, a 1.0 m drum, a 0.6 m pentagonal prism) at seeded places near CIRCLED_AT (seeded yaw), 1 m or more from the
    walls, each circled at its body radius (the phone, held HAND_FORWARD_M ahead, 1.3-1.5 m from its centre), in
    CIRCLED's order, the walk staying 0.5 m clear of every obstacle and of the walls. The phone is held at 1.6 m,
    tilted 18 deg down, so the top of the 1.5 m box is in view and the low prism's top from 1.1 m on.
    """
    from teacher_drake.world.scene_geometry import footprint_polygon

    room, _ = family_case(0)
    room = replace(room, half_x=5.0, half_y=3.5, objects=())
    walk = WalkSpec(pattern="circling", num_frames=num_frames, fps=10.0, height_m=1.6, tilt_deg=18.0, seed=26_004)
    hx, hy = room.half_x, room.half_y
    for _ in range(500):
        # Corners of a triangle, jittered and mirrored at random, walked in CIRCLED's order.
        centres = (CIRCLED_AT + rng.uniform(-0.25, 0.25, CIRCLED_AT.shape)) * [1.0, rng.choice([-1.0, 1.0])]
        objects = []
        for (ob, _), c in zip(CIRCLED, centres):
            yaw = float(rng.uniform(-np.pi, np.pi))
            if ob.shape == "prism":
                objects.append(replace(ob, vertices=tuple((float(c[0] + x), float(c[1] + y)) for x, y in ob.vertices)))
            else:
                objects.append(replace(ob, center=(float(c[0]), float(c[1])), yaw=yaw))
        orbits = tuple((float(c[0]), float(c[1]), r) for c, (_, r) in zip(centres, CIRCLED))
        walk = replace(walk, orbits=orbits)
        path = np.vstack([walk_poses(walk, room)[:, :2, 3], circling_path(orbits, np.linspace(0, 1, 400))[0]])
        inside = np.all(np.abs(path) < [hx - 0.5, hy - 0.5])  # the phone and the walks between the circles too
        polys = [footprint_polygon(ob) for ob in objects]
        reach = [float(np.max(np.linalg.norm(poly - c, axis=1))) for poly, c in zip(polys, centres)]
        from_walls = all(np.all(np.abs(poly) < [hx - 1.0, hy - 1.0]) for poly in polys)
        # Clear of the walk, and outside every other obstacle's circle (so no obstacle stands inside another's walk).
        clear = all(_clear_of(c, d, path, [], 0.5) for c, d in zip(centres, reach))
        outside = all(np.linalg.norm(centres[i] - centres[j]) >= orbits[j][2] for i in range(len(centres)) for j in range(len(centres)) if i != j)
        if inside and from_walls and clear and outside:
            return replace(room, objects=tuple(objects)), walk
    raise ValueError("circling_case: no layout found")


def render_case(folder: Path, room: RoomSpec, walk: WalkSpec, width: int = 640, height: int = 480, fov_y_deg: float = 50.0, reuse: bool = False) -> SyntheticVideo:
    """Build ``room`` in ``folder/room``, render ``walk`` and write ``folder/room.mp4`` (one frame per pose, at walk.fps).

    With ``reuse``, an existing ``folder/room.mp4`` is kept (the case is deterministic) and only the truth is rebuilt.
    """
    return _render(Path(folder), room, walk_poses(walk, room), width, height, fov_y_deg, walk.fps, reuse,
                   meta={"pattern": walk.pattern, "marker": room.marker, "room_m": [2 * room.half_x, 2 * room.half_y], "objects": len(room.objects),
                         "height_m": walk.height_m, "tilt_deg": walk.tilt_deg, "fps": walk.fps, "frames": walk.num_frames})


def render_poses(folder: Path, room: RoomSpec, X_WC: np.ndarray, fps: float = 30.0, width: int = 640, height: int = 480, fov_y_deg: float = 50.0) -> SyntheticVideo:
    """``room`` seen from the given camera poses X_WC (N, 4, 4; m), one frame each, written as ``folder/room.mp4``."""
    return _render(Path(folder), room, np.asarray(X_WC, float), width, height, fov_y_deg, fps, False, meta={"pattern": "poses", "marker": room.marker})


def render_video(folder: Path, num_frames: int = 48, width: int = 640, height: int = 480, fov_y_deg: float = 50.0, seed: int = 0, fps: float = 10.0) -> SyntheticVideo:
    """The original test room (seed ``seed``) and walking loop rendered into ``folder/room`` and ``folder/room.mp4``."""
    return _render(Path(folder), RoomSpec(seed=seed), walking_loop(num_frames, seed=seed), width, height, fov_y_deg, fps, False, meta={"pattern": "loop", "marker": "wall"})


def _render(folder: Path, room: RoomSpec, X_WC: np.ndarray, width: int, height: int, fov_y_deg: float, fps: float, reuse: bool, meta: dict) -> SyntheticVideo:
    from teacher_drake.world.render import SceneRenderer

    scene_dir = folder / "room"
    scene, objects = build_spec_room(scene_dir, room)
    video = folder / "room.mp4"
    if not (reuse and video.is_file()):
        renderer = SceneRenderer(scene, scene_dir)
        writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
        for X in X_WC:
            rgb = renderer.render(X, width, height, np.radians(fov_y_deg))
            writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        writer.release()
    return SyntheticVideo(video=video, scene_dir=scene_dir, scene=scene, X_WC=X_WC, marker_size_m=room.marker_size_m if room.marker != "none" else 0.0,
                          objects=objects, fov_y_deg=fov_y_deg, width=width, height=height, meta=meta)


@dataclass(frozen=True)
class PhoneSpec:
    """How a phone films a walk (:func:`phone_poses`, :func:`phone_frame`); times in s, angles in deg."""

    fps: float = 30.0
    duration_s: float = 60.0
    """Length of the video; the walk is repeated (a loop round again; the other walks back along the way, after a
    180 deg turn on the spot) until it is filled."""
    speed_mps: float = 0.5
    """Walking speed, m/s."""
    turn_deg_s: float = 60.0
    """Turning speed (on the spot and on the walk's bends), deg/s: a person turns 90 deg in 1-2 s."""
    sway_deg: float = 2.0
    """Slow wander of heading and tilt (a walking arm), rms, smoothed over ~1 s."""
    shake_deg: float = 0.3
    """Hand shake, rms, smoothed over ~0.1 s (rotation about each axis)."""
    shake_m: float = 0.005
    """Hand shake of the position, rms, m."""
    exposure_s: float = 1.0 / 60.0
    """Shutter time: the image is blurred along its motion over this time."""
    exposure_step_every_s: float = 5.0
    """Mean time between auto-exposure steps."""
    exposure_step: float = 0.15
    """Auto-exposure step: the image gain changes by a factor exp(N(0, this)), ramped over 0.3 s."""
    focal_breathing: float = 0.01
    """Focal length wander, rms, relative, smoothed over ~3 s."""
    noise_grey: float = 1.5
    """Sensor noise, grey levels (0-255) rms."""
    seed: int = 0


def _smooth_noise(rng: np.random.Generator, n: int, dims: int, smooth_frames: float) -> np.ndarray:
    """(n, dims) Gaussian noise low-passed over about ``smooth_frames`` frames, rms 1 per column."""
    from scipy.ndimage import gaussian_filter1d

    x = gaussian_filter1d(rng.standard_normal((n + 8 * int(smooth_frames) + 8, dims)), max(smooth_frames, 1e-3), axis=0)
    x = x[4 * int(smooth_frames) + 4:][:n]
    return x / np.maximum(x.std(axis=0), 1e-12)


def phone_path(pattern: str, hx: float, hy: float, phone: PhoneSpec) -> tuple[np.ndarray, np.ndarray]:
    """Body position (N, 2, m) and viewing heading (N, rad) at each of the N = duration_s * fps frames of ``pattern``
    walked in real time: at ``speed_mps``, never turning faster than ``turn_deg_s``; a loop is walked round again, the
    other walks back along the way after a 180 deg turn on the spot, until the video is full."""
    u = np.linspace(0.0, 1.0, 4001)
    p, h = body_path(pattern, hx, hy, u)
    h = np.unwrap(h)
    turn = np.radians(phone.turn_deg_s)
    dt = np.maximum(np.linalg.norm(np.diff(p, axis=0), axis=1) / phone.speed_mps, np.abs(np.diff(h)) / turn)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    period, spin = t[-1], (0.0 if pattern == "loop" else np.pi / turn)
    times = np.arange(int(round(phone.duration_s * phone.fps))) / phone.fps
    out_p, out_h = np.zeros((len(times), 2)), np.zeros(len(times))
    for k, tk in enumerate(times):
        n, r = divmod(tk, period + spin)
        if pattern == "loop":
            out_p[k] = np.interp(r, t, p[:, 0]), np.interp(r, t, p[:, 1])
            out_h[k] = np.interp(r, t, h) + n * (h[-1] - h[0])
            continue
        back = int(n) % 2 == 1
        if r < period:  # walking, forwards or back along the way (looking where it goes)
            q = period - r if back else r
            out_p[k] = np.interp(q, t, p[:, 0]), np.interp(q, t, p[:, 1])
            out_h[k] = np.interp(q, t, h) + (np.pi if back else 0.0)
        else:  # the turn on the spot at the end of a pass
            end = 0 if back else -1
            out_p[k] = p[end]
            out_h[k] = h[end] + (np.pi if back else 0.0) + (r - period) * turn
    return out_p, out_h


def phone_poses(walk: WalkSpec, room: RoomSpec, phone: PhoneSpec) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) X_WC of the phone along ``walk``'s pattern filmed as ``phone`` films (:func:`phone_path`; held
    HAND_FORWARD_M ahead of the body at walk.height_m, tilted walk.tilt_deg, with smooth sway and hand shake), and
    (N,) the focal length's scale per frame (1 + its breathing)."""
    rng = np.random.default_rng(phone.seed)
    body, heading = phone_path(walk.pattern, room.half_x, room.half_y, phone)
    n = len(heading)
    sway = np.radians(phone.sway_deg) * _smooth_noise(rng, n, 2, phone.fps)
    shake = np.radians(phone.shake_deg) * _smooth_noise(rng, n, 3, 0.1 * phone.fps)
    shake_p = phone.shake_m * _smooth_noise(rng, n, 3, 0.1 * phone.fps)
    focal = 1.0 + phone.focal_breathing * _smooth_noise(rng, n, 1, 3.0 * phone.fps)[:, 0]
    heading = heading + sway[:, 0] + shake[:, 0]
    poses = []
    for k, ((x, y), h) in enumerate(zip(body, heading)):
        p = np.array([x + HAND_FORWARD_M * np.cos(h), y + HAND_FORWARD_M * np.sin(h), walk.height_m]) + shake_p[k]
        poses.append(phone_pose(p, h, np.radians(walk.tilt_deg) + sway[k, 1] + shake[k, 1], shake[k, 2]))
    return np.array(poses), focal


def exposure_gains(phone: PhoneSpec, n: int) -> np.ndarray:
    """(N,) image gain per frame, 1 at the start: at random times (a Poisson process, every exposure_step_every_s on
    average) it steps to a new level exp(N(0, exposure_step)), ramped over 0.3 s, as a phone's auto exposure does
    (levels drawn about 1, not about the last one: the exposure hunts round its target, it does not drift away)."""
    rng = np.random.default_rng(phone.seed + 1)
    log_gain = np.zeros(n)
    ramp = max(1, int(round(0.3 * phone.fps)))
    k = 0
    while True:
        k += max(1, int(round(rng.exponential(phone.exposure_step_every_s) * phone.fps)))
        if k >= n:
            return np.exp(log_gain)
        level = rng.normal(0.0, phone.exposure_step)
        log_gain[k:] = log_gain[k - 1] + (level - log_gain[k - 1]) * np.clip((np.arange(n - k) + 1) / ramp, 0.0, 1.0)


def phone_frame(rgb: np.ndarray, blur_px: np.ndarray, gain: float, noise_grey: float, rng: np.random.Generator) -> np.ndarray:
    """A rendered frame (RGB uint8) as the phone records it: blurred along ``blur_px`` (2,: the image motion during
    the shutter, px), times ``gain``, plus Gaussian noise of ``noise_grey`` grey levels."""
    image = rgb.astype(np.float32)
    length = float(np.linalg.norm(blur_px))
    if length >= 1.0:
        size = int(np.ceil(length)) | 1
        kernel = np.zeros((size, size), np.float32)
        c, d = size // 2, blur_px / length * (length - 1) / 2
        cv2.line(kernel, (int(round(c - d[0])), int(round(c - d[1]))), (int(round(c + d[0])), int(round(c + d[1]))), 1.0, 1, cv2.LINE_AA)
        image = cv2.filter2D(image, -1, kernel / kernel.sum())
    image = image * gain + rng.normal(0.0, noise_grey, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8)


def image_motion_px(X_WC_a: np.ndarray, X_WC_b: np.ndarray, focal_px: float, depth_m: float = 2.5) -> np.ndarray:
    """(2,) image motion (px) of the point ``depth_m`` ahead of camera b's centre between pose a and pose b."""
    p_W = X_WC_b[:3, :3] @ np.array([0.0, 0.0, depth_m]) + X_WC_b[:3, 3]
    p_a = X_WC_a[:3, :3].T @ (p_W - X_WC_a[:3, 3])
    return -focal_px * p_a[:2] / p_a[2]


def phone_case(seed: int, duration_s: float = 60.0) -> tuple[RoomSpec, WalkSpec, PhoneSpec]:
    """Family room ``seed`` (:func:`family_case`: its room, textures repeating or not, walk pattern) filmed by a phone
    for ``duration_s`` (:class:`PhoneSpec`, seeded by ``seed``)."""
    room, walk = family_case(seed)
    return room, walk, PhoneSpec(duration_s=duration_s, seed=30_000 + seed)


def render_phone(folder: Path, room: RoomSpec, walk: WalkSpec, phone: PhoneSpec, width: int = 640, height: int = 480, fov_y_deg: float = 50.0,
                 reuse: bool = False) -> SyntheticVideo:
    """Build ``room`` in ``folder/room`` and write ``folder/room.mp4`` as the phone films ``walk`` (phone.fps; blur,
    exposure, noise and focal per :class:`PhoneSpec`); the truth has the poses and the focal scale per frame.
    A full 60 s video is 1800 renders. With ``reuse``, an existing video is kept."""
    from teacher_drake.world.render import SceneRenderer

    X_WC, focal_scale = phone_poses(walk, room, phone)
    scene_dir = Path(folder) / "room"
    scene, objects = build_spec_room(scene_dir, room)
    video = Path(folder) / "room.mp4"
    truth = SyntheticVideo(video=video, scene_dir=scene_dir, scene=scene, X_WC=X_WC, marker_size_m=room.marker_size_m if room.marker != "none" else 0.0,
                           objects=objects, fov_y_deg=fov_y_deg, width=width, height=height, focal_scale=focal_scale,
                           meta={"pattern": walk.pattern, "marker": room.marker, "fps": phone.fps, "frames": len(X_WC), "duration_s": phone.duration_s, "phone": True})
    if reuse and video.is_file():
        return truth
    renderer = SceneRenderer(scene, scene_dir)
    gains = exposure_gains(phone, len(X_WC))
    rng = np.random.default_rng(phone.seed + 2)
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), phone.fps, (width, height))
    for k, X in enumerate(X_WC):
        focal = truth.focal_px * focal_scale[k]
        rgb = renderer.render(X, width, height, 2 * np.arctan(0.5 * height / focal))
        per_frame = image_motion_px(X_WC[max(k - 1, 0)], X, focal)
        writer.write(cv2.cvtColor(phone_frame(rgb, per_frame * phone.exposure_s * phone.fps, gains[k], phone.noise_grey, rng), cv2.COLOR_RGB2BGR))
    writer.release()
    return truth


def render_depth(video: SyntheticVideo, X_WC: np.ndarray, width: int | None = None, height: int | None = None, focal_scale: float = 1.0) -> np.ndarray:
    """True depth (along +z_C, m; inf where nothing is hit) of the rendered room from pose X_WC, by Drake's VTK depth camera.

    The truth for the dense depth stage: the same scene, camera model and field of view as the video (a phone
    video's frame n: ``focal_scale = video.focal_scale[n]``).
    """
    from pydrake.geometry import ClippingRange, DepthRange, DepthRenderCamera, RenderCameraCore
    from pydrake.math import RigidTransform
    from pydrake.systems.sensors import CameraInfo

    from teacher_drake.world.drake_scene import RENDERER, DrakeScene

    width, height = width or video.width, height or video.height
    drake = DrakeScene(video.scene, video.scene_dir)
    fov_y = 2 * np.arctan(np.tan(0.5 * np.radians(video.fov_y_deg)) / focal_scale)
    core = RenderCameraCore(RENDERER, CameraInfo(width, height, fov_y), ClippingRange(0.05, 50.0), RigidTransform())
    camera = DepthRenderCamera(core, DepthRange(0.06, 49.0))
    image = drake.query().RenderDepthImage(camera, drake.scene_graph.world_frame_id(), RigidTransform(np.asarray(X_WC)))
    return np.array(image.data[:, :, 0], dtype=np.float32)

"""A seeded, textured test room and a phone-like video of it, for round-trip checks.

The room (walls as thin textured boxes, textured floor, a few box and cylinder
obstacles, an ArUco marker on a wall shown as a textured mesh quad) is written
as a scene folder and rendered with ``teacher_drake.render.SceneRenderer`` along
a walking loop at phone height. The truth (scene, X_WC per frame, marker size)
comes back with the video, so tests and benchmarks compare against it.
Frames: W (metres, z up, floor at z = 0); C OpenCV (+z forward, +x right, +y down).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from teacher_drake.scene import Floor, Light, Lighting, Obstacle, Scene, save_scene

MARKER_ID = 7
MARKER_DICT = "DICT_4X4_50"


@dataclass(frozen=True)
class SyntheticVideo:
    """A rendered test video and the truth behind it."""

    video: Path
    scene_dir: Path
    scene: Scene
    X_WC: np.ndarray
    """(N, 4, 4) pose of the camera in W for decoded frame n, m."""
    marker_size_m: float
    objects: tuple[str, ...]
    """Names of the free-standing obstacles (not walls, not the marker)."""


def _noise_texture(rng: np.random.Generator, color: tuple[float, float, float], size: int) -> np.ndarray:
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
    """Write a 6 m x 5 m test room scene into ``folder``; returns it and the free-standing obstacle names.

    Walls are 0.1 m thick boxes 2.4 m high just outside the boundary; the ArUco
    marker (``MARKER_DICT`` id ``MARKER_ID``, ``marker_size_m`` black square plus a
    white border of one module) hangs on the +x wall, centre 1.2 m high.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    hx, hy, wall_h, t = 3.0, 2.5, 2.4, 0.1
    obstacles = []
    walls = {
        "wall_px": ((hx + t / 2, 0.0), (t, 2 * hy + 2 * t)),
        "wall_nx": ((-hx - t / 2, 0.0), (t, 2 * hy + 2 * t)),
        "wall_py": ((0.0, hy + t / 2), (2 * hx, t)),
        "wall_ny": ((0.0, -hy - t / 2), (2 * hx, t)),
    }
    for k, (name, (center, size)) in enumerate(walls.items()):
        color = tuple(rng.uniform(0.4, 0.9, 3))
        # One texture tile spans the whole wall: a repeating pattern would make false matches.
        tex = _write_png(folder / f"{name}.png", _noise_texture(rng, color, 1024))
        obstacles.append(Obstacle(name=name, shape="box", height=wall_h, center=center, size=size, texture=tex, texture_size_m=2 * hx + 2 * t))
    objects = [
        Obstacle(name="box_a", shape="box", height=0.8, center=(0.55, 0.35), size=(0.6, 0.4), yaw=0.4),
        Obstacle(name="box_b", shape="box", height=0.5, center=(-0.6, -0.3), size=(0.5, 0.5), yaw=-0.2),
        Obstacle(name="drum", shape="cylinder", height=1.0, center=(-0.35, 0.6), radius=0.2),
    ]
    for ob in objects:
        tex = _write_png(folder / f"{ob.name}.png", _noise_texture(rng, tuple(rng.uniform(0.3, 0.9, 3)), 512))
        obstacles.append(Obstacle(**{**ob.__dict__, "texture": tex, "texture_size_m": 2.0}))
    # The marker: a quad 5 mm in front of the +x wall's inner face, facing -x.
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, MARKER_DICT))
    modules = 6  # 4x4 bits plus the black border; the white margin adds one module a side
    marker = cv2.aruco.generateImageMarker(dictionary, MARKER_ID, 40 * modules)
    marker = cv2.copyMakeBorder(marker, 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255)
    full = marker_size_m * (modules + 2) / modules
    x, yc, zc, h = hx - 0.005, -0.8, 1.2, full / 2
    # Seen from inside (looking along +x), +y is to the left.
    corners = np.array([[x, yc + h, zc + h], [x, yc - h, zc + h], [x, yc - h, zc - h], [x, yc + h, zc - h]])
    mesh = _marker_mesh(folder, corners, cv2.cvtColor(marker, cv2.COLOR_GRAY2RGB))
    obstacles.append(Obstacle(name="marker", shape="box", height=zc + h, center=(hx + 0.02, yc), size=(0.02, full), mesh=mesh))
    floor_tex = _write_png(folder / "floor.png", _noise_texture(rng, (0.75, 0.7, 0.6), 2048))
    scene = Scene(
        name=f"test_room_{seed}",
        boundary=((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)),
        obstacles=tuple(obstacles),
        floor=Floor(color=(0.8, 0.8, 0.8), texture=floor_tex, texture_size_m=2 * hx),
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
    return scene, tuple(ob.name for ob in objects)


def walking_loop(num_frames: int, seed: int = 0, height_m: float = 1.4) -> np.ndarray:
    """(N, 4, 4) X_WC along an elliptical walk (radii 2.2 m x 1.8 m) at phone height, looking across the room.

    The camera looks at a point 0.9 m past the room centre at 0.5 m height, so
    every frame sees floor, obstacles and the far walls; a little seeded jitter
    in height and aim makes it phone-like.
    """
    from teacher_drake.render import look_at

    rng = np.random.default_rng(seed)
    poses = []
    for k, a in enumerate(np.linspace(0.0, 2 * np.pi, num_frames, endpoint=False)):
        p = np.array([2.2 * np.cos(a), 1.8 * np.sin(a), height_m + 0.03 * rng.standard_normal()])
        target = np.array([-0.9 * np.cos(a + 0.5), -0.9 * np.sin(a + 0.5), 0.5]) + 0.05 * rng.standard_normal(3)
        poses.append(look_at(p, target))
    return np.array(poses)


def render_video(folder: Path, num_frames: int = 48, width: int = 640, height: int = 480, fov_y_deg: float = 50.0, seed: int = 0, fps: float = 10.0) -> SyntheticVideo:
    """Build the room in ``folder/room``, render the loop and write ``folder/room.mp4`` (one frame per pose)."""
    from teacher_drake.render import SceneRenderer

    folder = Path(folder)
    scene_dir = folder / "room"
    marker_size_m = 0.4
    scene, objects = build_room(scene_dir, seed=seed, marker_size_m=marker_size_m)
    X_WC = walking_loop(num_frames, seed=seed)
    renderer = SceneRenderer(scene, scene_dir)
    video = folder / "room.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    for X in X_WC:
        rgb = renderer.render(X, width, height, np.radians(fov_y_deg))
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()
    return SyntheticVideo(video=video, scene_dir=scene_dir, scene=scene, X_WC=X_WC, marker_size_m=marker_size_m, objects=objects)

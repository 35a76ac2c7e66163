"""Episode videos: the camera view beside a top-down map with trajectories, human, goal and interventions.

The camera view is re-rendered from the episode's path at a viewing size (the
robot's own frames are tiny), with the trial's human body at its recorded
positions. ``compose`` is pure; ``write_episode_video`` writes an MP4 via imageio.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import imageio.v2 as imageio
import numpy as np

from teacher_drake.world.episode import EpisodeResult
from teacher_drake.world.render import SceneRenderer, fov_y_from_x, robot_camera_pose
from teacher_drake.world.scene import CameraConfig, Scene
from teacher_drake.world.topdown import TopDownMap

_log = logging.getLogger(__name__)


CAPTION_FONT, CAPTION_SCALE, CAPTION_ORIGIN, CAPTION_PAD = cv2.FONT_HERSHEY_SIMPLEX, 0.5, (6, 18), 3
"""The top-left caption: white text, thickness 1, on a dark box ``CAPTION_PAD`` px around it."""


def caption_box(caption: str) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) px of the caption's dark box in a composed frame."""
    (w, h), baseline = cv2.getTextSize(caption, CAPTION_FONT, CAPTION_SCALE, 1)
    x, y = CAPTION_ORIGIN
    return x - CAPTION_PAD, y - h - CAPTION_PAD, x + w + CAPTION_PAD, y + baseline + CAPTION_PAD


def compose(view: np.ndarray, top: np.ndarray, caption: str = "") -> np.ndarray:
    """``view`` (H, W, 3) and the map ``top`` side by side at the map's height; even sizes (for H.264).

    The caption is drawn once, white on a dark box: a thick outline under thin text does not work
    with Hershey fonts, whose glyphs advance wider at thickness 2, so the two copies drift apart.
    """
    h = top.shape[0]
    w = int(round(view.shape[1] * h / view.shape[0]))
    left = cv2.resize(view, (w, h), interpolation=cv2.INTER_AREA if view.shape[0] > h else cv2.INTER_LINEAR)
    img = np.concatenate([left, top], axis=1)
    if caption:
        x0, y0, x1, y1 = caption_box(caption)
        cv2.rectangle(img, (x0, max(y0, 0)), (x1, y1), (20, 20, 20), cv2.FILLED)
        cv2.putText(img, caption, CAPTION_ORIGIN, CAPTION_FONT, CAPTION_SCALE, (255, 255, 255), 1, cv2.LINE_AA)
    return img[: img.shape[0] // 2 * 2, : img.shape[1] // 2 * 2]


def _headings(path: np.ndarray) -> np.ndarray:
    """Walking direction per sample of a (T, 2) path, held while standing, rad."""
    out = np.zeros(len(path))
    heading = 0.0
    for k in range(len(path)):
        d = path[min(k + 1, len(path) - 1)] - path[max(k - 1, 0)]
        if np.linalg.norm(d) > 1e-3:
            heading = float(np.arctan2(d[1], d[0]))
        out[k] = heading
    return out


def episode_frames(
    result: EpisodeResult,
    scene: Scene,
    folder: Path,
    *,
    view_size: tuple[int, int] | None = None,
    camera: CameraConfig | None = None,
    px_per_m: float = 20.0,
    overlay: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> Iterator[np.ndarray]:
    """Yield one composed RGB frame per state of ``result`` (camera view | top-down map).

    ``view_size`` (width, height) px of the re-rendered camera view; default: the map's height at the camera's aspect ratio.
    ``overlay(view, k)``: drawn on the camera view of each state k that decided a command (k < len(result.u_nom)),
    e.g. the demo's nominal and filtered commands (``student_edge.overlay.draw_commands``).
    """
    cam = camera or scene.camera
    renderer = SceneRenderer(scene, folder, human=result.trial.human.body)
    top = TopDownMap(scene, px_per_m)
    if view_size is None:
        h = top.size[1] // 2 * 2
        view_size = (int(round(h * cam.width / cam.height)) // 2 * 2, h)
    fov_y = fov_y_from_x(np.deg2rad(cam.fov_x_deg), *view_size)
    headings = _headings(result.human_path)
    goal = np.asarray(result.trial.goal)
    dt = result.time_s / max(1, len(result.path) - 1)
    for k in range(len(result.path)):
        x = result.path[k]
        renderer.set_human_pose(*result.human_path[k], headings[k])
        view = renderer.render(robot_camera_pose(*x[:3], cam.mount_forward_m, cam.mount_height_m, np.deg2rad(cam.pitch_deg)), *view_size, fov_y)
        if overlay is not None and k < len(result.u_nom):
            view = overlay(view, k)
        m = top.draw(result.path[: k + 1], result.human_path[: k + 1], goal, interventions=result.interventions[:k])
        ended = k == len(result.path) - 1
        caption = f"{result.policy}+{result.filter} t={dt * k:4.1f}s v={x[3]:.2f}" + (f"  {result.outcome}" if ended else "")
        yield compose(view, m, caption)


def write_episode_video(result: EpisodeResult, scene: Scene, folder: Path, out: Path, *, fps: float = 10.0, **kwargs) -> Path:
    """Write ``result`` as an MP4 at ``out`` (camera view beside the map); returns ``out``."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with imageio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=2) as writer:
        for frame in episode_frames(result, scene, folder, **kwargs):
            writer.append_data(frame)
    _log.info("wrote %s (%d frames)", out, len(result.path))
    return out

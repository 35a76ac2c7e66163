"""A plain-numpy view of a pycolmap sparse model, optionally moved into the world frame W.

``cam_from_world`` here maps points of the model's own world frame into the
camera frame (OpenCV axes). After :meth:`SparseModel.transformed` with the
``world_from_model`` similarity of the align stage, that world frame is W
(metres, z up, floor at z = 0).

Pixels follow COLMAP: the centre of the top-left pixel is (0.5, 0.5). OpenCV
(detections, image arrays) puts it at (0, 0); convert with :data:`OPENCV_TO_COLMAP_PX`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from reconstruct.frames import frame_index

OPENCV_TO_COLMAP_PX = 0.5
"""Add to an OpenCV pixel coordinate to get COLMAP's (subtract for the other way)."""


@dataclass(frozen=True)
class SparseModel:
    """Registered frames, 3-D points and 2-D observations of one SfM model."""

    names: tuple[str, ...]
    """Image file names, sorted by decoded video frame index."""
    frame_indices: np.ndarray
    """(N,) decoded video frame index of each registered image."""
    cam_from_world: np.ndarray
    """(N, 3, 4) [R | t]: p_C = R @ p_World + t."""
    points: np.ndarray
    """(P, 3) 3-D points in the world frame of this model."""
    colors: np.ndarray
    """(P, 3) uint8 RGB of the points."""
    point_ids: np.ndarray
    """(P,) pycolmap point3D ids."""
    track_lengths: np.ndarray
    """(P,) number of frames observing each point."""
    errors: np.ndarray
    """(P,) mean reprojection error of each point, px."""
    observations: tuple[tuple[np.ndarray, np.ndarray], ...]
    """Per image: (K, 2) keypoint pixels and (K,) row into ``points`` of each triangulated keypoint."""
    camera: object
    """The shared pycolmap.Camera (intrinsics and distortion, px); with a focal length per frame
    (SfmConfig.refine_focal_per_frame), the median frame's."""
    frame_cameras: tuple = ()
    """Per image, its own pycolmap.Camera where the model has one per frame (SfmConfig.refine_focal_per_frame; the
    dense stage warps each frame from its own camera to ``camera``); empty when every frame has ``camera``."""

    @property
    def centers(self) -> np.ndarray:
        """(N, 3) camera centres in the model's world frame."""
        R = self.cam_from_world[:, :, :3]
        t = self.cam_from_world[:, :, 3]
        return -np.einsum("nji,nj->ni", R, t)

    def transformed(self, scale: float, R: np.ndarray, t: np.ndarray) -> SparseModel:
        """The same model in a new world frame: p_new = scale * R @ p_old + t."""
        R_cw = self.cam_from_world[:, :, :3] @ R.T
        centers = scale * self.centers @ R.T + t
        t_cw = -np.einsum("nij,nj->ni", R_cw, centers)
        return replace(self, cam_from_world=np.concatenate([R_cw, t_cw[:, :, None]], axis=2), points=scale * self.points @ R.T + t)

    def camera_of(self, i: int):
        """Image ``i``'s own pycolmap.Camera: its ``frame_cameras`` entry where the model has one per frame, else ``camera``."""
        return self.frame_cameras[i] if self.frame_cameras else self.camera

    def project(self, i: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (M, 2) and depths (M,) of world points (M, 3) in image ``i``, through its own camera (depth <= 0: behind)."""
        p_C = points @ self.cam_from_world[i, :, :3].T + self.cam_from_world[i, :, 3]
        return img_from_cam(self.camera_of(i), p_C), p_C[:, 2]

    def rays(self, i: int, pixels: np.ndarray) -> np.ndarray:
        """Undistorted normalized image coordinates (M, 2) of pixels (M, 2) of image ``i``, through its own camera: the
        camera ray is (x, y, 1)."""
        return np.asarray(self.camera_of(i).cam_from_img(np.ascontiguousarray(pixels, dtype=float)))

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the frames, px."""
        return int(self.camera.width), int(self.camera.height)


def img_from_cam(camera, p_C: np.ndarray) -> np.ndarray:
    """Pixels (M, 2) of camera-frame points (M, 3) (no cheirality check), for a pycolmap.Camera.

    Plain numpy for the pinhole and radial models COLMAP fits to phone videos
    (pycolmap's per-point binding is ~10x slower); other models go through pycolmap.
    """
    z = np.where(np.abs(p_C[:, 2]) < 1e-12, 1e-12, p_C[:, 2])
    u, v = p_C[:, 0] / z, p_C[:, 1] / z
    params = np.asarray(camera.params, float)
    name = camera.model.name
    if name in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        fx = fy = params[0]
        cx, cy = params[1], params[2]
        r2 = u * u + v * v
        radial = 1.0
        if name != "SIMPLE_PINHOLE":
            radial = 1.0 + params[3] * r2 + (params[4] * r2 * r2 if name == "RADIAL" else 0.0)
        return np.column_stack([fx * u * radial + cx, fy * v * radial + cy])
    if name == "PINHOLE":
        return np.column_stack([params[0] * u + params[2], params[1] * v + params[3]])
    return np.asarray(camera.img_from_cam(np.ascontiguousarray(p_C, dtype=float), check_cheirality=False))


def median_focal_camera(model):
    """The camera of a pycolmap model's registered images with the median focal length (the shared camera when there is one; one per frame after SfmConfig.refine_focal_per_frame)."""
    cameras = sorted({model.images[i].camera_id for i in model.reg_image_ids()}, key=lambda c: model.cameras[c].mean_focal_length())
    return model.cameras[cameras[len(cameras) // 2]]


def load(model_dir: Path) -> SparseModel:
    """Read a pycolmap model folder into a :class:`SparseModel` (frames ordered by video index)."""
    import pycolmap

    rec = pycolmap.Reconstruction(str(model_dir))
    point_ids = np.array(sorted(rec.points3D), dtype=np.int64)
    row_of = {int(pid): k for k, pid in enumerate(point_ids)}
    points = np.array([rec.points3D[int(p)].xyz for p in point_ids], dtype=float).reshape(-1, 3)
    colors = np.array([rec.points3D[int(p)].color for p in point_ids], dtype=np.uint8).reshape(-1, 3)
    track_lengths = np.array([rec.points3D[int(p)].track.length() for p in point_ids], dtype=np.int64)
    errors = np.array([rec.points3D[int(p)].error for p in point_ids], dtype=float)
    images = sorted((rec.images[i] for i in rec.reg_image_ids()), key=lambda im: frame_index(im.name))
    poses, observations = [], []
    for im in images:
        poses.append(np.asarray(im.cam_from_world().matrix()))
        pts = [(p.xy, row_of[int(p.point3D_id)]) for p in im.points2D if p.has_point3D() and int(p.point3D_id) in row_of]
        xy = np.array([p[0] for p in pts], dtype=float).reshape(-1, 2)
        rows = np.array([p[1] for p in pts], dtype=np.int64)
        observations.append((xy, rows))
    return SparseModel(
        names=tuple(im.name for im in images),
        frame_indices=np.array([frame_index(im.name) for im in images], dtype=np.int64),
        cam_from_world=np.array(poses, dtype=float).reshape(-1, 3, 4),
        points=points,
        colors=colors,
        point_ids=point_ids,
        track_lengths=track_lengths,
        errors=errors,
        observations=tuple(observations),
        camera=median_focal_camera(rec),
        frame_cameras=tuple(rec.cameras[im.camera_id] for im in images) if len({im.camera_id for im in images}) > 1 else (),
    )

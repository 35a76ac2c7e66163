"""Depth images of a scene's exact obstacle geometry from the robot camera (Drake RenderEngineVtk).

Used by the NeRF-CBF-like baseline (``teacher_drake.baselines.nerf_cbf``), which renders the
depth it expects at predicted future states. The scene graph holds every obstacle's exact
collision prism (``drake_scene.proximity_shape``: Cylinder, Box or Convex) with a perception
role, and optionally the human as its collision cylinder (footprint radius, standing height)
placed at a given position. The floor is left out: it is not an obstacle to a ground robot,
so every finite depth is an obstacle or the human.

The camera matches the robot's: the same image size, the vertical field of view derived from
the horizontal one with square pixels (``render.fov_y_from_x``), the same near/far clipping
and the same mount (``render.robot_camera_pose``). Depth is Drake's: the distance along the
camera's +z axis, m; ``inf`` where nothing lies within far_m, 0 nearer than near_m.
Frames: W world (z up), C camera (+z forward, +x right, +y down).
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import (
    ClippingRange,
    Cylinder,
    DepthRange,
    DepthRenderCamera,
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    MakeRenderEngineVtk,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    RenderLabel,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.systems.sensors import CameraInfo

from teacher_drake.world.drake_scene import as_rigid_transform, planar_pose, proximity_shape
from teacher_drake.world.render import fov_y_from_x, robot_camera_pose
from teacher_drake.world.scene import CameraConfig, Scene

RENDERER = "vtk_depth"
_PARKED = RigidTransform([1e4, 1e4, -100.0])
"""Where the human waits when there is none to show (far beyond any far clip)."""


def _perception(label: int) -> PerceptionProperties:
    props = PerceptionProperties()
    props.AddProperty("label", "id", RenderLabel(label))
    return props


class DepthRenderer:
    """Renders depth images of ``scene``'s obstacles (and a human cylinder) seen by the robot camera ``camera``."""

    def __init__(self, scene: Scene, camera: CameraConfig) -> None:
        self.camera_config = camera
        self.scene_graph = SceneGraph()
        self.scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(RenderEngineVtkParams()))
        self.source_id = self.scene_graph.RegisterSource("dcbf_depth")
        for ob in scene.obstacles:
            shape, X_WG = proximity_shape(ob)
            inst = GeometryInstance(X_WG, shape, f"{ob.name}/depth")
            inst.set_perception_properties(_perception(1))
            self.scene_graph.RegisterAnchoredGeometry(self.source_id, inst)
        self.human_frame = self.scene_graph.RegisterFrame(self.source_id, GeometryFrame("human"))
        self.context = self.scene_graph.CreateDefaultContext()
        self._human_id = None
        self._human_size: tuple[float, float] | None = None
        self._poses = FramePoseVector()
        self._poses.set_value(self.human_frame, _PARKED)
        self._pose_port = self.scene_graph.get_source_pose_port(self.source_id)
        self._pose_port.FixValue(self.context, self._poses)
        fov_y = fov_y_from_x(np.deg2rad(camera.fov_x_deg), camera.width, camera.height)
        self.info = CameraInfo(camera.width, camera.height, fov_y)
        """Intrinsics (identical to the robot's RGB camera)."""
        core = RenderCameraCore(RENDERER, self.info, ClippingRange(camera.near_m, camera.far_m), RigidTransform())
        self._camera = DepthRenderCamera(core, DepthRange(camera.near_m, camera.far_m))

    def set_human(self, p_WH: np.ndarray | None, radius_m: float = 0.25, height_m: float = 1.75) -> None:
        """Show the human as a cylinder (radius, height, m) standing at ``p_WH`` (2,) in W; None hides it."""
        if p_WH is None:
            self._poses.set_value(self.human_frame, _PARKED)
        else:
            p = np.asarray(p_WH, float)
            if p.shape != (2,) or not np.all(np.isfinite(p)):
                raise ValueError(f"p_WH must be 2 finite numbers (m), got {p_WH!r}")
            if not (radius_m > 0.0 and height_m > 0.0):
                raise ValueError(f"human radius and height must be > 0 m, got {radius_m}, {height_m}")
            size = (float(radius_m), float(height_m))
            if size != self._human_size:
                if self._human_id is not None:
                    self.scene_graph.RemoveGeometry(self.context, self.source_id, self._human_id)
                inst = GeometryInstance(RigidTransform([0.0, 0.0, 0.5 * size[1]]), Cylinder(*size), "human/depth")
                inst.set_perception_properties(_perception(2))
                self._human_id = self.scene_graph.RegisterGeometry(self.context, self.source_id, self.human_frame, inst)
                self._human_size = size
            self._poses.set_value(self.human_frame, planar_pose(p[0], p[1], 0.0))
        self._pose_port.FixValue(self.context, self._poses)

    def camera_pose(self, x: np.ndarray) -> np.ndarray:
        """4x4 X_WC of the robot camera for robot state ``x`` (px, py, psi, ...)."""
        cam = self.camera_config
        return robot_camera_pose(float(x[0]), float(x[1]), float(x[2]), cam.mount_forward_m, cam.mount_height_m, np.deg2rad(cam.pitch_deg))

    def render(self, X_WC: np.ndarray | RigidTransform) -> np.ndarray:
        """float32 (H, W) depth along +z_C, m, seen from camera pose X_WC (inf: nothing within far_m)."""
        query = self.scene_graph.get_query_output_port().Eval(self.context)
        image = query.RenderDepthImage(self._camera, self.scene_graph.world_frame_id(), as_rigid_transform(X_WC, "X_WC"))
        return np.array(image.data[:, :, 0])

    def pixel_rays_C(self) -> np.ndarray:
        """(H, W, 3) ray of each pixel in C scaled to unit depth (z = 1): a pixel's point is depth * ray.

        RenderEngineVtk's pixel (u, v) samples the ray through (u + 1/2, v + 1/2) of the camera's intrinsic
        matrix (principal point ((W - 1) / 2, (H - 1) / 2)): a half-pixel offset measured against exact
        planes and pinned by the tests.
        """
        K = self.info.intrinsic_matrix()
        u, v = np.meshgrid(np.arange(self.info.width()) + 0.5, np.arange(self.info.height()) + 0.5)
        return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], axis=-1)

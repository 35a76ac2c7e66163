"""The Drake side of a scene: one SceneGraph hosting the static geometry, the robot and the human.

Static obstacles are registered with a proximity role (their exact footprint
prism: Cylinder, Box or Convex) and a perception role (the generated textured
visual, or the scene's own OBJ mesh). The floor has a perception role only.
The robot R (a vertical cylinder, proximity only: the camera rides on it) and
the human H (a vertical cylinder for proximity plus a textured body for
perception) are frames whose poses in W are set before each query.

Rendering uses RenderEngineVtk through ``QueryObject.RenderColorImage``;
signed distances use ``ComputeSignedDistancePairwiseClosestPoints``. Frames:
W world (z up), C camera (Drake/OpenCV: +z forward, +x right, +y down),
R robot (+x forward), H human (+x forward); all on the floor except C.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from pydrake.common import MemoryFile
from pydrake.geometry import (
    Box,
    CollisionFilterDeclaration,
    ClippingRange,
    ColorRenderCamera,
    Convex,
    Cylinder,
    FramePoseVector,
    GeometryFrame,
    GeometryId,
    GeometryInstance,
    GeometrySet,
    InMemoryMesh,
    LightParameter,
    MakeRenderEngineVtk,
    Mesh,
    PerceptionProperties,
    ProximityProperties,
    QueryObject,
    RenderCameraCore,
    RenderEngineVtkParams,
    RenderLabel,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo

from teacher_drake.world.human_body import HumanBody, body_parts
from teacher_drake.world.scene import Obstacle, Scene, SceneError
from teacher_drake.world.scene_geometry import footprint_polygon
from teacher_drake.world.visual_mesh import TexturedMesh, horizontal_tiles, merge, prism, to_mtl, to_obj

RENDERER = "vtk"
FLOOR_MARGIN_M = 12.0
"""The generated floor extends this far beyond the boundary's bounding box, so its edge is rarely in view."""
FLOOR_ATLAS = 4
"""The floor texture is tiled this many times per side into one image, so one floor quad spans that many tiles."""
ROBOT_BODY_HEIGHT_M = 0.5
"""Height of the robot's proximity cylinder, m (obstacles all stand on the floor, so any height > 0 works)."""
_WHITE = (1.0, 1.0, 1.0)
_FLOOR_LABEL, _HUMAN_LABEL, _STATIC_LABEL = 1, 2, 3


@dataclass(frozen=True)
class RenderStyle:
    """Appearance knobs for domain randomisation (identity by default)."""

    light_scale: float = 1.0
    """Multiplies every light's intensity."""
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Multiplies the diffuse colour of every generated static visual and the floor."""
    background: tuple[float, float, float] | None = None
    """Replaces the scene's background colour when given, RGB in [0, 1]."""


_EYE3 = np.eye(3)


def as_rigid_transform(X: np.ndarray | RigidTransform, name: str = "X") -> RigidTransform:
    """A RigidTransform from a 4x4 homogeneous matrix (or pass one through); clear error otherwise."""
    if isinstance(X, RigidTransform):
        return X
    X = np.asarray(X, float)
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        raise ValueError(f"{name}: expected a finite 4x4 pose matrix, got shape {X.shape}")
    R = X[:3, :3]
    # |R^T R - I| <= 1e-6 entrywise (np.allclose's atol without its per-call overhead; this runs every frame)
    if not np.abs(R.T @ R - _EYE3).max() <= 1e-6 or np.linalg.det(R) < 0.0:
        raise ValueError(f"{name}: the upper-left 3x3 block is not a rotation")
    U, _, Vt = np.linalg.svd(R)
    return RigidTransform(RotationMatrix(U @ Vt), X[:3, 3])


def planar_pose(x: float, y: float, yaw: float, z: float = 0.0) -> RigidTransform:
    """X_WF of a frame F at (x, y, z) in W rotated by ``yaw`` about +z_W."""
    return RigidTransform(RotationMatrix.MakeZRotation(yaw), [x, y, z])


def _png_bytes(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image[:, :, ::-1]))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _textured_shape(name: str, mesh: TexturedMesh, color: tuple[float, float, float], texture: Path | bytes | None) -> Mesh:
    """An in-memory OBJ + MTL (+ texture) Drake Mesh."""
    suffix = texture.suffix.lower() if isinstance(texture, Path) else ".png"
    tex_name = f"t{suffix}"
    supporting = {"m.mtl": MemoryFile(to_mtl("m", color, tex_name if texture is not None else None), ".mtl", f"{name}.mtl")}
    if isinstance(texture, Path):
        supporting[tex_name] = MemoryFile(texture.read_bytes(), suffix, str(texture))
    elif texture is not None:
        supporting[tex_name] = MemoryFile(texture, suffix, f"{name}.png")
    obj = MemoryFile(to_obj(mesh, "m.mtl", "m"), ".obj", f"{name}.obj")
    return Mesh(InMemoryMesh(mesh_file=obj, supporting_files=supporting), 1.0)


def _asset(folder: Path, rel: str, what: str) -> Path:
    path = folder / rel
    if not path.is_file():
        raise SceneError(f"{what}: file {rel!r} not found in {folder}")
    return path


def _perception(label: int) -> PerceptionProperties:
    """Perception role without material properties, so the OBJ's MTL (colour, texture) applies."""
    props = PerceptionProperties()
    props.AddProperty("label", "id", RenderLabel(label))
    return props


def proximity_shape(ob: Obstacle) -> tuple[object, RigidTransform]:
    """The exact collision prism of ``ob`` and its pose X_WG."""
    if ob.shape == "cylinder":
        return Cylinder(ob.radius, ob.height), planar_pose(*ob.center, 0.0, 0.5 * ob.height)
    if ob.shape == "box":
        return Box(ob.size[0], ob.size[1], ob.height), planar_pose(*ob.center, ob.yaw, 0.5 * ob.height)
    poly = footprint_polygon(ob)
    k = len(poly)
    lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for z in (0.0, ob.height) for x, y in poly]
    lines.append("f " + " ".join(str(i + 1) for i in reversed(range(k))))
    lines.append("f " + " ".join(str(k + i + 1) for i in range(k)))
    lines += [f"f {i + 1} {(i + 1) % k + 1} {k + (i + 1) % k + 1} {k + i + 1}" for i in range(k)]
    return Convex(InMemoryMesh(mesh_file=MemoryFile("\n".join(lines) + "\n", ".obj", f"{ob.name}.obj")), 1.0), RigidTransform()


class DrakeScene:
    """A SceneGraph holding one scene's static geometry, optionally a robot disc and a human body.

    Args:
        scene: the scene description.
        folder: the scene folder (textures and meshes are relative to it).
        robot_radius: register a robot cylinder of this radius (m) for distance queries; None for none.
        human: register a human with this body; None for none.
        style: appearance knobs (domain randomisation).
    """

    def __init__(
        self,
        scene: Scene,
        folder: Path,
        *,
        robot_radius: float | None = None,
        human: HumanBody | None = None,
        style: RenderStyle = RenderStyle(),
    ) -> None:
        self.scene = scene
        self.folder = Path(folder)
        self.scene_graph = SceneGraph()
        self._add_renderer(style)
        self.source_id = self.scene_graph.RegisterSource("dcbf_world")
        self.static_ids: dict[GeometryId, str] = {}
        """Proximity geometry of each static obstacle -> obstacle name."""
        self._register_floor(style)
        self._register_obstacles(style)
        self.robot_frame = None
        self.robot_id: GeometryId | None = None
        if robot_radius is not None:
            self.robot_frame = self.scene_graph.RegisterFrame(self.source_id, GeometryFrame("robot"))
            inst = GeometryInstance(RigidTransform([0, 0, 0.5 * ROBOT_BODY_HEIGHT_M]), Cylinder(robot_radius, ROBOT_BODY_HEIGHT_M), "robot")
            inst.set_proximity_properties(ProximityProperties())
            self.robot_id = self.scene_graph.RegisterGeometry(self.source_id, self.robot_frame, inst)
        self.human_frame = None
        self.human_id: GeometryId | None = None
        self._human_visual_ids: list[GeometryId] = []
        self.human_body: HumanBody | None = None
        if human is not None:
            self.human_frame = self.scene_graph.RegisterFrame(self.source_id, GeometryFrame("human"))
        self.context = self.scene_graph.CreateDefaultContext()
        self._poses = FramePoseVector()
        for frame in (self.robot_frame, self.human_frame):
            if frame is not None:
                self._poses.set_value(frame, RigidTransform([1e3, 1e3, -10.0]))
        self._dirty = True
        self._cameras: dict[tuple[int, int, float], ColorRenderCamera] = {}
        if human is not None:
            self.set_human_body(human)

    # -- building ---------------------------------------------------------------------------------

    def _add_renderer(self, style: RenderStyle) -> None:
        lighting = self.scene.lighting
        lights = []
        for light in lighting.lights:
            if light.kind not in ("directional", "point"):
                raise SceneError(f"light kind {light.kind!r}: expected 'directional' or 'point'")
            lights.append(
                LightParameter(
                    type=light.kind,
                    color=Rgba(*light.color, 1.0),
                    frame="world",
                    intensity=light.intensity * style.light_scale,
                    direction=list(light.direction),
                    position=list(light.position),
                )
            )
        if lighting.headlight > 0.0:
            lights.append(LightParameter(type="directional", frame="camera", direction=[0.0, 0.0, 1.0], intensity=lighting.headlight * style.light_scale))
        params = RenderEngineVtkParams()
        params.lights = lights
        params.default_clear_color = list(style.background or lighting.background)
        self.scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(params))

    def _register_floor(self, style: RenderStyle) -> None:
        floor = self.scene.floor
        if floor.mesh:
            self._register_mesh_file(floor.mesh, "floor")
        else:
            b = np.asarray(self.scene.boundary, float)
            lo, hi = b.min(axis=0) - FLOOR_MARGIN_M, b.max(axis=0) + FLOOR_MARGIN_M
            rect = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
            color = tuple(c * t for c, t in zip(floor.color, style.tint, strict=True))
            tile_m = floor.texture_size_m
            texture: bytes | None = None
            if floor.texture:
                # FLOOR_ATLAS x FLOOR_ATLAS tiles per quad: far fewer triangles for the software rasteriser
                image = cv2.imread(str(_asset(self.folder, floor.texture, "floor texture")), cv2.IMREAD_COLOR)
                if image is None:
                    raise SceneError(f"floor texture {floor.texture!r} is not a readable image")
                texture = _png_bytes(np.tile(image[:, :, ::-1], (FLOOR_ATLAS, FLOOR_ATLAS, 1)))
                tile_m *= FLOOR_ATLAS
            shape = _textured_shape("floor", horizontal_tiles(rect, 0.0, tile_m), color, texture)  # type: ignore[arg-type]
            inst = GeometryInstance(RigidTransform(), shape, "floor")
            inst.set_perception_properties(_perception(_FLOOR_LABEL))
            self.scene_graph.RegisterAnchoredGeometry(self.source_id, inst)

    def _register_mesh_file(self, rel: str, what: str) -> None:
        """A scene's own textured OBJ (vertices in W) as a perception-only anchored visual."""
        path = _asset(self.folder, rel, f"{what} mesh")
        visual = GeometryInstance(RigidTransform(), Mesh(str(path)), f"{what}/visual")
        visual.set_perception_properties(_perception(_FLOOR_LABEL if what == "floor" else _STATIC_LABEL))
        try:
            self.scene_graph.RegisterAnchoredGeometry(self.source_id, visual)
        except RuntimeError as err:
            raise SceneError(f"{what} mesh {rel!r}: RenderEngineVtk cannot load it: {err}") from None

    def _register_obstacles(self, style: RenderStyle) -> None:
        """Collision prisms one by one; generated visuals merged per material (fewer render actors, faster frames)."""
        groups: dict[tuple[str, tuple[float, float, float]], list[TexturedMesh]] = {}
        for ob in self.scene.obstacles:
            shape, X_WG = proximity_shape(ob)
            collision = GeometryInstance(X_WG, shape, f"{ob.name}/collision")
            collision.set_proximity_properties(ProximityProperties())
            self.static_ids[self.scene_graph.RegisterAnchoredGeometry(self.source_id, collision)] = ob.name
            if ob.mesh:
                self._register_mesh_file(ob.mesh, f"obstacle {ob.name!r}")
                continue
            if ob.texture:
                _asset(self.folder, ob.texture, f"obstacle {ob.name!r} texture")
            center = np.asarray(ob.center, float) if ob.shape == "cylinder" else None
            color = tuple(c * t for c, t in zip(ob.color, style.tint, strict=True))
            # discs get ~10 cm facets (8 to 32): smooth normals hide the facets, and fewer triangles render faster
            segments = int(np.clip(np.ceil(2.0 * np.pi * ob.radius / 0.1), 8, 32))
            groups.setdefault((ob.texture, color), []).append(prism(footprint_polygon(ob, segments), 0.0, ob.height, ob.texture_size_m, smooth_center=center))  # type: ignore[arg-type]
        for i, ((texture, color), meshes) in enumerate(groups.items()):
            shape = _textured_shape(f"static_{i}", merge(meshes), color, self.folder / texture if texture else None)
            visual = GeometryInstance(RigidTransform(), shape, f"static_visual_{i}")
            visual.set_perception_properties(_perception(_STATIC_LABEL))
            self.scene_graph.RegisterAnchoredGeometry(self.source_id, visual)

    def set_human_body(self, body: HumanBody) -> None:
        """Replace the human's geometry (collision cylinder and textured body) with ``body``'s, in the context."""
        if self.human_frame is None:
            raise RuntimeError("this DrakeScene has no human (human=None)")
        if body == self.human_body:
            return
        sg, ctx, src = self.scene_graph, self.context, self.source_id
        for gid in ([self.human_id] if self.human_id is not None else []) + self._human_visual_ids:
            sg.RemoveGeometry(ctx, src, gid)
        collision = GeometryInstance(RigidTransform([0, 0, 0.5 * body.height_m]), Cylinder(body.radius_m, body.height_m), "human/collision")
        collision.set_proximity_properties(ProximityProperties())
        self.human_id = sg.RegisterGeometry(ctx, src, self.human_frame, collision)
        if self.static_ids:
            statics = GeometrySet(list(self.static_ids))
            sg.collision_filter_manager(ctx).Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(self.human_id), statics))
        self._human_visual_ids = []
        for part in body_parts(body):
            inst = GeometryInstance(RigidTransform(), _textured_shape(f"human_{part.name}", part.mesh, _WHITE, _png_bytes(part.texture)), f"human/{part.name}")
            inst.set_perception_properties(_perception(_HUMAN_LABEL))
            self._human_visual_ids.append(sg.RegisterGeometry(ctx, src, self.human_frame, inst))
        self.human_body = body
        self._dirty = True

    # -- poses and queries ------------------------------------------------------------------------

    def set_robot_pose(self, x: float, y: float, psi: float) -> None:
        """Place the robot frame R at (x, y) m in W with heading ``psi`` rad."""
        if self.robot_frame is None:
            raise RuntimeError("this DrakeScene has no robot (robot_radius=None)")
        self._poses.set_value(self.robot_frame, planar_pose(x, y, psi))
        self._dirty = True

    def set_human_pose(self, x: float, y: float, heading: float) -> None:
        """Place the human frame H at (x, y) m in W facing ``heading`` rad."""
        if self.human_frame is None:
            raise RuntimeError("this DrakeScene has no human (human=None)")
        self._poses.set_value(self.human_frame, planar_pose(x, y, heading))
        self._dirty = True

    def query(self) -> QueryObject:
        """The SceneGraph query object at the current poses."""
        if self._dirty:
            if self.robot_frame is not None or self.human_frame is not None:
                self.scene_graph.get_source_pose_port(self.source_id).FixValue(self.context, self._poses)
            self._dirty = False
        return self.scene_graph.get_query_output_port().Eval(self.context)

    def camera(self, width: int, height: int, fov_y_rad: float) -> ColorRenderCamera:
        """A (cached) colour camera of the given size and vertical field of view, clipped by the scene camera's near/far."""
        if not (isinstance(width, (int, np.integer)) and isinstance(height, (int, np.integer)) and width > 0 and height > 0):
            raise ValueError(f"image size must be positive integers, got {width}x{height}")
        if not 0.0 < fov_y_rad < np.pi:
            raise ValueError(f"fov_y_rad must lie in (0, pi), got {fov_y_rad}")
        key = (int(width), int(height), float(fov_y_rad))
        if key not in self._cameras:
            cam = self.scene.camera
            core = RenderCameraCore(RENDERER, CameraInfo(int(width), int(height), float(fov_y_rad)), ClippingRange(cam.near_m, cam.far_m), RigidTransform())
            self._cameras[key] = ColorRenderCamera(core, False)
        return self._cameras[key]

    def render(self, X_WC: np.ndarray | RigidTransform, width: int, height: int, fov_y_rad: float) -> np.ndarray:
        """RGB image uint8 (height, width, 3) seen from camera pose X_WC (C: +z forward, +x right, +y down)."""
        camera = self.camera(width, height, fov_y_rad)
        image = self.query().RenderColorImage(camera, self.scene_graph.world_frame_id(), as_rigid_transform(X_WC, "X_WC"))
        return np.array(image.data[:, :, :3])

    def human_mask(self, X_WC: np.ndarray | RigidTransform, width: int, height: int, fov_y_rad: float) -> np.ndarray:
        """bool (height, width): the pixels where the human is drawn from camera pose X_WC (the label image)."""
        camera = self.camera(width, height, fov_y_rad)
        image = self.query().RenderLabelImage(camera, self.scene_graph.world_frame_id(), as_rigid_transform(X_WC, "X_WC"))
        return np.asarray(image.data)[:, :, 0] == _HUMAN_LABEL

    def robot_distances(self, max_distance: float = np.inf) -> tuple[float, float]:
        """(robot-static, robot-human) surface distances, m (negative in penetration; inf if absent or beyond ``max_distance``)."""
        if self.robot_id is None:
            raise RuntimeError("this DrakeScene has no robot (robot_radius=None)")
        d_static, d_human = np.inf, np.inf
        for pair in self.query().ComputeSignedDistancePairwiseClosestPoints(max_distance):
            if self.robot_id not in (pair.id_A, pair.id_B):
                continue
            other = pair.id_B if pair.id_A == self.robot_id else pair.id_A
            if other == self.human_id:
                d_human = min(d_human, pair.distance)
            elif other in self.static_ids:
                d_static = min(d_static, pair.distance)
        return d_static, d_human

    def static_distance_to_point(self, p_WQ: np.ndarray) -> float:
        """Signed distance from point Q (3,) in W to the nearest static obstacle surface, m (negative inside)."""
        results = self.query().ComputeSignedDistanceToPoint(np.asarray(p_WQ, float), np.inf)
        return float(min((r.distance for r in results if r.id_G in self.static_ids), default=np.inf))

"""Watch an episode live in Drake's Meshcat (a browser view served by pydrake).

Usage: ``view = MeshcatView(world.scene)``, then ``watch_episode(view, world, trial, policy)``
and open ``view.url()`` in a browser.
Obstacles are drawn as their collision prisms in their colours, the robot as a
blue disc with a heading marker, the human as a cylinder with a head, the goal
as a green disc.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform

from teacher_drake.world.drake_scene import planar_pose
from teacher_drake.world.episode import EpisodeResult, run_episode
from teacher_drake.world.human_body import HumanBody
from teacher_drake.policy import NominalPolicy, SafetyFilter
from teacher_drake.world.scene import Scene
from teacher_drake.world.scene_geometry import footprint_polygon
from teacher_drake.world.scenarios import Trial
from teacher_drake.world.simulation import StepRecord, World


class MeshcatView:
    """A Meshcat scene mirroring a World (pass ``meshcat`` to share one server)."""

    def __init__(self, scene: Scene, meshcat: Meshcat | None = None, robot_radius: float = 0.25) -> None:
        self.meshcat = meshcat or Meshcat()
        m = self.meshcat
        m.Delete("/dcbf")
        for ob in scene.obstacles:
            rgba = Rgba(*ob.color, 1.0)
            path = f"/dcbf/scene/{ob.name}"
            if ob.shape == "cylinder":
                m.SetObject(path, Cylinder(ob.radius, ob.height), rgba)
                m.SetTransform(path, planar_pose(*ob.center, 0.0, 0.5 * ob.height))
            elif ob.shape == "box":
                m.SetObject(path, Box(ob.size[0], ob.size[1], ob.height), rgba)
                m.SetTransform(path, planar_pose(*ob.center, ob.yaw, 0.5 * ob.height))
            else:
                poly = footprint_polygon(ob)
                k = len(poly)
                verts = np.vstack([np.column_stack([poly, np.zeros(k)]), np.column_stack([poly, np.full(k, ob.height)])]).T
                faces = [[i, (i + 1) % k, k + (i + 1) % k] for i in range(k)] + [[i, k + (i + 1) % k, k + i] for i in range(k)]
                faces += [[k, k + i, k + i + 1] for i in range(1, k - 1)]
                m.SetTriangleMesh(path, verts, np.array(faces).T, rgba)
        m.SetObject("/dcbf/robot/body", Cylinder(robot_radius, 0.3), Rgba(0.15, 0.45, 0.9, 1.0))
        m.SetTransform("/dcbf/robot/body", RigidTransform([0.0, 0.0, 0.15]))
        m.SetObject("/dcbf/robot/nose", Box(0.25, 0.06, 0.06), Rgba(1.0, 1.0, 1.0, 1.0))
        m.SetTransform("/dcbf/robot/nose", RigidTransform([robot_radius, 0.0, 0.3]))
        self._body: HumanBody | None = None

    def url(self) -> str:
        """Where to point a browser."""
        return self.meshcat.web_url()

    def start(self, trial: Trial) -> None:
        """Show ``trial``'s goal and human body."""
        m = self.meshcat
        m.SetObject("/dcbf/goal", Cylinder(1.0, 0.01), Rgba(0.2, 0.7, 0.25, 0.4))
        m.SetTransform("/dcbf/goal", planar_pose(*trial.goal, 0.0, 0.005))
        body = trial.human.body
        if body != self._body:
            m.SetObject("/dcbf/human/body", Cylinder(body.radius_m, 0.8 * body.height_m), Rgba(*body.shirt, 1.0))
            m.SetTransform("/dcbf/human/body", RigidTransform([0.0, 0.0, 0.4 * body.height_m]))
            m.SetObject("/dcbf/human/head", Sphere(0.065 * body.height_m), Rgba(*body.skin, 1.0))
            m.SetTransform("/dcbf/human/head", RigidTransform([0.0, 0.0, 0.935 * body.height_m]))
            self._body = body

    def update(self, record: StepRecord) -> None:
        """Move the robot and the human to ``record``'s state (use as ``run_episode(on_step=...)``)."""
        x = record.x
        self.meshcat.SetTransform("/dcbf/robot", planar_pose(x[0], x[1], x[2]))
        heading = float(np.arctan2(record.v_WH[1], record.v_WH[0])) if np.linalg.norm(record.v_WH) > 1e-3 else 0.0
        self.meshcat.SetTransform("/dcbf/human", planar_pose(record.p_WH[0], record.p_WH[1], heading))


def watch_episode(view: MeshcatView, world: World, trial: Trial, policy: NominalPolicy, safety_filter: SafetyFilter | None = None, realtime: bool = True) -> EpisodeResult:
    """Run one episode while ``view`` shows it (at the control rate in wall-clock time when ``realtime``)."""
    view.start(trial)
    period = world.config.history.control_period_s
    clock = {"next": time.monotonic()}

    def show(record: StepRecord) -> None:
        view.update(record)
        if realtime:
            clock["next"] += period
            time.sleep(max(0.0, clock["next"] - time.monotonic()))

    return run_episode(world, trial, policy, safety_filter, on_step=show)

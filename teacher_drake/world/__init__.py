"""The Drake-hosted world: scenes as files (``scene``, the built-in ``scenes/`` and ``builtin_scenes``,
``scene_check``, ``scene_geometry``), the Drake diagram and its VTK cameras (``drake_scene``, ``render``,
``depth_render``, ``textures``, ``visual_mesh``, ``randomization``), the walking human (``human``,
``human_body``), the robot's integrator (``robot``), seeded trials (``scenarios``), the stepped world and its
observations (``simulation``), one episode's loop and outcome rule (``episode``), and the views of a run
(``topdown``, ``video``, ``meshcat_view``). It may import the teacher's mathematics (``teacher_drake.cbf``)
and the shared root modules; nothing above it."""

"""Digital twin from a phone video: frames, pycolmap SfM, gravity and metric scale, obstacles, a scene folder.

Stages (each ``main(conf, inputs..., out_dir) -> Path``, skipped when its output is complete):

- :mod:`reconstruct.frames`    video -> sharp, evenly spread frames + timestamps
- :mod:`reconstruct.sfm`       frames -> pycolmap sparse model (cam_from_world in COLMAP's frame M)
- :mod:`reconstruct.align`     floor plane (gravity) + metric scale -> ``world_from_model`` similarity
- :mod:`reconstruct.obstacles` walls, obstacle footprints, navigable region in W
- :mod:`reconstruct.export`    scene.yaml + textured OBJ meshes (teacher_drake.world.scene format)

:func:`reconstruct.pipeline.run` chains them and writes reconstruction_report.json and
map.png; ``dcbf reconstruct`` (:mod:`dcbf.commands.reconstruct`) is the CLI over it.
Frames: ``cam_from_world`` on this side; :func:`reconstruct.geometry.X_WC_from_cam_from_world`
converts to the simulator's X_WC. W: metres, z up, floor at z = 0.
It may import ``teacher_drake`` below it (the scene format and its geometry, the world's renderer, the shared
root modules) but not its datasets or baselines, and nothing of ``student_edge``, ``export`` or the application
``dcbf`` above it.
"""

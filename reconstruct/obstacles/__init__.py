"""Stage 4: walls, obstacle footprints and the navigable region, from dense depth (default) or from the sparse points.

:func:`main` is the stage (``geometry.json`` and ``free_space.png``, skipped when complete); it runs one
of two builders, each a short chain of the named steps in the modules beside it:

- ``dense_geometry`` (``source = 'dense'``, issue 26): the dense stage's depth maps fused into an
  occupied / free / unknown voxel grid (reconstruct.fusion); walls through the occupied surface,
  obstacles its other occupied voxels, each completed only where the unknown space is enclosed by
  what was seen or, behind a single seen face, up to ``max_fill_m`` (``back_inferred``); each records
  the share of its perimeter seen, for the observed-share quality gates;
- ``sparse_geometry`` (``source = 'sparse'``, the path before issue 26): from the SfM points, with
  viewing rays carving free space and one-sided blobs completed behind their faces.

The steps, in the order a reader follows them: ``grid`` (the x-y grid and polygon primitives), ``walls``
(vertical planes, joined at corners), ``free_space`` (the navigable region, what rays saw empty),
``footprints`` (a box, a disc or a prism fitted to one convex part), ``faces`` (a dense footprint moved
in onto its seen faces, the box chosen over the hull), ``completion`` (the unseen space behind seen
faces) and ``measures`` (what the quality gates read: coverage, frames in view, perimeter shares).
All in W: metres, z up, floor at z = 0. The package imports only ``reconstruct`` modules below it
(config, errors, geometry, fusion, dense) and ``teacher_drake.world.scene_geometry``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np

from reconstruct import provenance
from reconstruct.config import ObstaclesConfig
from reconstruct.obstacles import dense_geometry, sparse_geometry

STAGE_VERSION = 9
"""Bumped when the stage's output changes for the same inputs: an older geometry.json is recomputed, not reused
(version 2: free-space carving, one-sided completion, the ``coverage`` record of the missed-obstacle gate;
version 3: footprints from the fused dense depth by default, ``observed`` shares, ``source``; version 4: copies of a
wall take no wall place; version 5: the voxel grid reaches as far as the dense depth; version 6: a dense footprint
rests only on surface points with column support, :func:`dense_geometry.column_supported`; version 7: each dense obstacle records
its ``frames_in_view``; version 8: a dense footprint sits on its face points, :func:`faces.fit_to_faces`, and a small obstacle is not
cut into parts, :func:`footprints.convex_parts`; version 9: a box seen at one corner is a box, not the hull of its two faces,
:func:`faces.choose_box`)."""
GEOMETRY_JSON = "geometry.json"
FREE_SPACE_PNG = "free_space.png"

_log = logging.getLogger(__name__)


def main(conf: ObstaclesConfig, sfm_dir: Path, align_json: Path, out_dir: Path, dense_json: Path | None = None, fusion_conf=None) -> Path:
    """Stage: geometry of the SfM model moved into W; returns ``out_dir/geometry.json`` (skips if it and free_space.png
    exist and were made by this stage version and config, from the same aligned model and dense depth;
    reconstruct.provenance).

    ``conf.source`` 'dense' needs the dense stage's ``dense_json`` (reconstruct.dense) and a FusionConfig.
    """
    from dataclasses import asdict

    from reconstruct.align import load_world_model

    out_dir = Path(out_dir)
    out_file = out_dir / GEOMETRY_JSON
    made_by = provenance.made_by(STAGE_VERSION, conf, {"align": Path(align_json)})
    if conf.source == "dense":
        if dense_json is None or fusion_conf is None:
            raise ValueError("obstacles: source 'dense' needs the dense stage's output and a FusionConfig")
        made_by["fusion"] = asdict(fusion_conf)
        made_by["dense"] = json.loads(Path(dense_json).read_text())["made_by"]
    elif conf.source != "sparse":
        raise ValueError(f"obstacles.source {conf.source!r}: use 'dense' or 'sparse'")
    if out_file.is_file() and (out_dir / FREE_SPACE_PNG).is_file():
        if json.loads(out_file.read_text()).get("made_by") == made_by:
            _log.info("obstacles: %s exists, skipping", out_file)
            return out_file
        _log.info("obstacles: %s was made by another version or config of this stage; recomputing", out_file)
    world_model = load_world_model(sfm_dir, align_json)
    if conf.source == "dense":
        from reconstruct import dense

        data, free = dense_geometry.build_geometry_dense(conf, fusion_conf, world_model, dense.load(Path(dense_json).parent / dense.DEPTH_NPZ))
    else:
        data, free = sparse_geometry.build_geometry(conf, world_model)
    data["made_by"] = made_by
    out_dir.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_dir / FREE_SPACE_PNG), free.astype(np.uint8) * 255)
    out_file.write_text(json.dumps(data, indent=1))
    _log.info("obstacles: %d walls, %d footprints, free space %.1f m^2", len(data["walls"]), len(data["obstacles"]), data["free_area_m2"])
    return out_file

"""Geometry from the dense depth fused into an occupied / free / unknown voxel grid (``source = 'dense'``, issue 26).

The dense stage's depth maps (reconstruct.dense) are fused into voxels (reconstruct.fusion); walls
are vertical planes through the occupied surface, obstacles its other occupied voxels (labelled in
3-D, fragments merged), each completed only where the unknown space is enclosed by what was seen or,
behind a single seen face, up to ``max_fill_m`` (marked ``back_inferred``); a drum's disc follows
from its seen arc. Each obstacle records the share of its perimeter that was seen, and the geometry
the share of the navigable boundary that was seen, for the observed-share quality gates.
:func:`build_geometry_dense` reads top to bottom as those steps. All in W: metres, z up, floor at z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from reconstruct.config import ObstaclesConfig
from reconstruct.obstacles.completion import sweep_behind
from reconstruct.obstacles.faces import box_on_faces, choose_box, fit_to_faces
from reconstruct.obstacles.footprints import DISC_SEGMENTS, Footprint, arc_disc, convex_parts, fit_part
from reconstruct.obstacles.free_space import column_any, floor_points, free_of, navigable_region, seen_free_below, top_seen
from reconstruct.obstacles.grid import Grid, convex_hull, fill_holes, floor_extent
from reconstruct.obstacles.measures import coverage, frames_in_view, perimeter_share
from reconstruct.obstacles.walls import Wall, find_walls, join_walls, near_walls, opaque_walls

DENSE_GRID_REACH_M = 3.0
"""The fused voxel grid extends at most this far beyond the sparse floor points and the cameras (m): it bounds the
grid's memory whatever the depth maps' outliers."""


@dataclass(frozen=True)
class Surface:
    """The fused grid as the footprint steps read it: its occupied surface points and what rays saw free."""

    grid: Grid
    """The x-y grid of the voxel columns (cell = voxel edge)."""
    voxel: float
    """Voxel edge, m."""
    points: np.ndarray
    """(M, 3) one surface point per occupied voxel, W, m."""
    view: np.ndarray
    """(M, 2) each point's mean horizontal viewing direction (unit; zero when unobserved)."""
    ijk: np.ndarray
    """(M, 3) the points' voxel indices (x, y, z)."""
    zc: np.ndarray
    """(Z,) voxel layer centres, m."""
    free3: np.ndarray
    """(X, Y, Z) bool: voxels a ray crossed (fusion.FREE)."""


@dataclass(frozen=True)
class Fragment:
    """One group of an obstacle's surface points whose voxel columns touch, before fragments of one obstacle merge."""

    points: np.ndarray
    """(M,) bool over the surface points: this fragment's."""
    observed: np.ndarray
    """Grid mask of its observed columns (closed by one cell)."""
    swept: np.ndarray
    """Grid mask of the unknown cells swept behind its faces (:func:`sweep_behind`)."""


def build_geometry_dense(conf: ObstaclesConfig, fusion_conf, world_model, depth_frames) -> tuple[dict, np.ndarray]:
    """Walls, footprints, navigable region and free space from the depth maps fused into an occupied / free / unknown grid.

    Walls: vertical planes (RANSAC) through the occupied voxels' surface points. Obstacles:
    the other occupied voxels ``dense_min_height_m`` to ``max_height_m`` above the floor,
    closed by one voxel and labelled in 3-D (26-connected); fragments whose columns touch
    are one obstacle. Each obstacle's cells are its observed columns, the unknown cells they
    enclose, and the unknown space swept behind its faces (:func:`sweep_behind`, at most
    ``max_fill_m``) until a cell is seen free below its top. Fragments whose cells then touch
    are merged. Its footprint and height rest on its surface points with column support (:func:`column_supported`:
    a stray hit alone in its voxel column below the top is dropped). Its height is the top of those points. The report keeps, per obstacle, the share of
    its perimeter that was observed and whether its back was inferred.

    Args:
        fusion_conf: reconstruct.config.FusionConfig. depth_frames: reconstruct.dense.DepthFrames (in W).
    Returns:
        the geometry.json content (as build_geometry, plus ``observed``) and the free-space mask.
    """
    from reconstruct import fusion

    points, centers = world_model.points, world_model.centers
    floor = floor_points(points, conf)
    vgrid = voxel_grid(points[floor, :2], centers[:, :2], depth_frames, fusion_conf)
    grid = Grid(vgrid.x0, vgrid.y0, vgrid.voxel, (vgrid.shape[1], vgrid.shape[0]))
    fused = fusion.fuse(depth_frames, vgrid, fusion_conf)
    surface, view, ijk = fused.surface_points()
    s = Surface(grid, vgrid.voxel, surface, view, ijk, vgrid.centers_z(), fused.state == fusion.FREE)

    above = surface[:, 2] >= conf.dense_min_height_m
    wall_surface = fused.surface_points(far=True)[0]
    wall_surface = wall_surface[wall_surface[:, 2] >= conf.dense_min_height_m]
    walls, wall_top_seen = dense_walls(wall_surface, centers, conf)
    is_wall = above & near_walls(surface, walls, conf.dense_wall_clearance_m)
    region = dense_region(s, points[floor, :2], centers[:, :2], walls, conf)

    band = obstacle_band(s, is_wall, grid.dilate(region, 0.3), conf)
    n_groups, group_of_point, columns = column_groups(s, kept_voxels(s, band, vgrid.shape, conf))
    # The fill behind a face stops at a wall (and at the clearance in front of it), and within max_fill_m of the
    # navigable region (the space behind an obstacle is not navigable: nobody saw its floor).
    at_walls = near_walls(grid.centers().reshape(-1, 2), walls, conf.dense_wall_clearance_m).reshape(grid.shape) if walls else np.zeros(grid.shape, bool)
    fragments = sweep_fragments(s, n_groups, group_of_point, columns.astype(bool), ~grid.dilate(region, conf.max_fill_m) | at_walls, conf)
    footprints, records = [], []
    for members in merge_fragments(fragments, grid):
        for fp, record in obstacle_footprints(s, members, walls, conf):
            footprints.append(fp)
            records.append(record)
    image_size = depth_frames.depth.shape[:0:-1]
    for fp, rec in zip(footprints, records):
        # Every registered frame counts, not only those with a depth map (DenseConfig.max_frames): they share the depth maps' pinhole camera.
        rec["frames_in_view"] = frames_in_view(world_model.cam_from_world, depth_frames.K, image_size, fp.polygon, fp.height, conf.view_max_distance_m)
    free = free_of(region, footprints, grid)
    seen_xy = np.vstack([surface[above & (surface[:, 2] <= conf.max_height_m), :2], wall_surface[wall_surface[:, 2] <= conf.max_height_m, :2]])
    data = {
        "walls": [w.__dict__ | {"top_seen": seen} for w, seen in zip(walls, wall_top_seen)],
        "obstacles": [
            {"shape": f.shape, "footprint": f.polygon.tolist(), "height": f.height, "center": list(f.center), "size": list(f.size), "yaw": f.yaw, "radius": f.radius,
             "one_sided": False, **rec}
            for f, rec in zip(footprints, records)
        ],
        "boundary": grid.contour_polygon(region).tolist(),
        "grid": {"x0": grid.x0, "y0": grid.y0, "cell_m": grid.cell, "shape": list(grid.shape)},
        "free_area_m2": float(free.sum() * grid.cell**2),
        "coverage": coverage(surface[band], footprints, grid, conf),
        "observed": {
            "boundary_share": boundary_share(region, seen_xy, grid),
            "obstacle_shares": [r["observed_share"] for r in records],
            "voxels": {"occupied": int((fused.state == fusion.OCCUPIED).sum()), "free": int(s.free3.sum()), "unknown": int((fused.state == fusion.UNKNOWN).sum())},
        },
        "source": "dense",
    }
    return data, free


def voxel_grid(floor_xy: np.ndarray, camera_xy: np.ndarray, depth_frames, fusion_conf):
    """The fusion.VoxelGrid round the floor's sparse points and the cameras (``floor_extent``), widened to where the
    dense depth reaches: all but its 0.1 % outliers on each side, at most DENSE_GRID_REACH_M beyond the sparse floor."""
    from reconstruct import fusion

    lo, hi = floor_extent(floor_xy, camera_xy)
    # A wall seen only at grazing angles has few sparse floor points in front of it, and a grid that ends short of it
    # can never find it.
    seen = np.vstack([depth_frames.points(i, stride=4)[0][:, :2] for i in range(len(depth_frames.names))] + [lo[None], hi[None]])
    lo = np.maximum(np.minimum(lo, np.percentile(seen, 0.1, axis=0) - 2 * fusion_conf.voxel_m), lo - DENSE_GRID_REACH_M)
    hi = np.minimum(np.maximum(hi, np.percentile(seen, 99.9, axis=0) + 2 * fusion_conf.voxel_m), hi + DENSE_GRID_REACH_M)
    return fusion.grid_around(lo, hi, fusion_conf)


def dense_walls(wall_surface: np.ndarray, centers: np.ndarray, conf: ObstaclesConfig) -> tuple[list[Wall], list[bool]]:
    """Walls through the fused surface points (P, 3) above the floor (copies of one wall's thick surface merged, planes
    with surfaces seen behind them dropped, ends joined), and whether each wall's top was seen.

    A wall lower than the highest camera has had its top seen; a wall whose top lies above every view is raised to
    ``conf.wall_height_min_m`` (its height seen is only where the views stopped).
    """
    walls, _ = find_walls(wall_surface, centers, replace(conf, wall_inlier_m=conf.dense_wall_inlier_m), merge_within_m=2 * conf.dense_wall_clearance_m)
    walls = join_walls(opaque_walls(walls, wall_surface))
    low_camera = float(centers[:, 2].max())
    walls = [replace(w, height=max(w.height, conf.wall_height_min_m)) if w.height < low_camera else w for w in walls]
    return walls, [bool(w.height >= low_camera) for w in walls]


def dense_region(s: Surface, floor_xy: np.ndarray, camera_xy: np.ndarray, walls: list[Wall], conf: ObstaclesConfig) -> np.ndarray:
    """The navigable region (grid mask): observed floor (sparse and dense), the walked path, and columns a ray crossed
    near the floor."""
    low = (s.zc > 0) & (s.zc < conf.dense_min_height_m + s.voxel)
    seen_free_floor = column_any(s.free3[:, :, low])
    floor_xy = np.vstack([floor_xy, s.points[s.points[:, 2] < conf.dense_min_height_m, :2]])
    return navigable_region(floor_xy, camera_xy, walls, s.grid, seen_free=seen_free_floor)


def obstacle_band(s: Surface, is_wall: np.ndarray, near_region: np.ndarray, conf: ObstaclesConfig) -> np.ndarray:
    """(M,) the surface points an obstacle may be made of: ``dense_min_height_m`` to ``max_height_m`` high, not a wall's,
    in a column of ``near_region`` (the navigable region and 0.3 m round it)."""
    band = (s.points[:, 2] >= conf.dense_min_height_m) & (s.points[:, 2] <= conf.max_height_m) & ~is_wall
    band &= near_region[s.ijk[:, 1], s.ijk[:, 0]]
    return band


def kept_voxels(s: Surface, band: np.ndarray, shape: tuple[int, int, int], conf: ObstaclesConfig) -> np.ndarray:
    """(M,) the ``band`` points in a 3-D component of at least ``min_obstacle_voxels`` occupied voxels (the band's voxels
    closed by one voxel, then labelled 26-connected)."""
    from scipy import ndimage

    occ3 = np.zeros(shape, bool)
    occ3[tuple(s.ijk[band].T)] = True
    closed = ndimage.binary_closing(occ3, structure=np.ones((3, 3, 3), bool)) | occ3
    labels3, n3 = ndimage.label(closed, structure=np.ones((3, 3, 3), bool))
    sizes = np.bincount(labels3[occ3], minlength=n3 + 1)
    keep3 = np.flatnonzero(sizes >= conf.min_obstacle_voxels)
    keep3 = keep3[keep3 > 0]
    comp_of_point = np.where(band, labels3[tuple(s.ijk.T)], 0)
    return np.isin(comp_of_point, keep3) & band


def column_groups(s: Surface, kept: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """One obstacle, one footprint: the ``kept`` points grouped by their columns, where touching (or overlapping)
    columns are one group. Returns the number of labels (0 = none), (M,) each point's group and the uint8 grid mask
    of the kept columns."""
    columns = np.zeros(s.grid.shape, np.uint8)
    columns[s.ijk[kept, 1], s.ijk[kept, 0]] = 1
    n2, labels2 = cv2.connectedComponents(cv2.dilate(columns, np.ones((3, 3), np.uint8)), connectivity=8)
    return n2, np.where(kept, labels2[s.ijk[:, 1], s.ijk[:, 0]], 0), columns


def sweep_fragments(s: Surface, n_groups: int, group_of_point: np.ndarray, all_observed: np.ndarray, blocked: np.ndarray,
                    conf: ObstaclesConfig) -> list[Fragment]:
    """Each group of at least ``min_obstacle_voxels`` points as a Fragment: its observed columns, and the unknown space
    swept behind its faces (:func:`sweep_behind`) up to a cell seen free below its top, another group's column or a
    ``blocked`` cell (a wall, or beyond the fill's reach)."""
    grid = s.grid
    fragments = []
    for g in range(1, n_groups):
        mine = group_of_point == g
        if mine.sum() < conf.min_obstacle_voxels:
            continue
        pts_g = s.points[mine]
        height = float(np.percentile(pts_g[:, 2], 97))
        observed = np.zeros(grid.shape, np.uint8)
        observed[s.ijk[mine, 1], s.ijk[mine, 0]] = 1
        observed = cv2.morphologyEx(observed, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool) | observed.astype(bool)
        seen_free = seen_free_below(s.free3, s.zc, height, conf.dense_min_height_m, s.voxel) & ~observed
        others = all_observed & ~observed
        swept = sweep_behind(pts_g[:, :2], s.view[mine], seen_free, others | blocked, grid, conf.max_fill_m) & ~observed
        fragments.append(Fragment(mine, observed, swept))
    return fragments


def merge_fragments(fragments: list[Fragment], grid: Grid) -> list[list[Fragment]]:
    """The fragments grouped into obstacles: fragments of one obstacle (faces seen apart, an L of two faces) whose cells
    touch once filled, and whose observed parts are within 0.25 m, are one obstacle (union-find; groups in the order of
    their first fragment)."""
    parent = list(range(len(fragments)))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    near_k = np.ones((2 * int(round(0.25 / grid.cell)) + 1,) * 2, np.uint8)
    for i, a in enumerate(fragments):
        grown = cv2.dilate((a.observed | a.swept).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        grown_obs = cv2.dilate(a.observed.astype(np.uint8), near_k).astype(bool)
        for j in range(i + 1, len(fragments)):
            b = fragments[j]
            if (grown & (b.observed | b.swept)).any() and (grown_obs & b.observed).any():
                parent[root(j)] = root(i)
    return [[f for i, f in enumerate(fragments) if root(i) == r0] for r0 in sorted({root(i) for i in range(len(fragments))})]


def obstacle_footprints(s: Surface, members: list[Fragment], walls: list[Wall], conf: ObstaclesConfig) -> list[tuple[Footprint, dict]]:
    """The footprints of one obstacle (its merged fragments) with their geometry.json records: a disc when its side
    points lie on an arc (:func:`arc_disc`), else one footprint per convex part of its cells (:func:`obstacle_cells`,
    :func:`seen_parts`, :func:`part_footprint`). Its footprint and height rest on its surface points with column
    support (:func:`column_supported`)."""
    grid = s.grid
    mine = np.logical_or.reduce([f.points for f in members])
    mine[mine] = column_supported(s.ijk[mine], s.points[mine, 2], conf.dense_min_column_voxels, s.voxel)
    pts_g = s.points[mine]
    observed = np.logical_or.reduce([f.observed for f in members])
    seen_top = top_seen(observed, float(np.percentile(pts_g[:, 2], 97)), s.free3, s.zc, s.voxel)
    disc = arc_disc(pts_g, conf)
    if disc is not None:
        fp, record = disc_footprint(disc, pts_g, observed, walls, grid, conf)
        return [(fp, record | {"fragments": len(members), "arc_seen_deg": disc[2], "top_seen": seen_top})]
    enclosed, swept, cells = obstacle_cells(observed, np.logical_or.reduce([f.swept for f in members]), pts_g, grid, conf)
    height = float(np.percentile(pts_g[:, 2], 97))
    rows, cols = np.nonzero(swept | enclosed)
    xy = np.vstack([pts_g[:, :2], grid.centers()[rows, cols]])
    r, c = grid.cells(xy)
    n = len(pts_g)
    out = []
    for part in seen_parts(cells, r[:n], c[:n], grid, conf):
        in_part = part[r, c]
        if in_part[:n].sum() < 3 or part.sum() * grid.cell**2 < conf.min_area_m2:
            continue
        fit = part_footprint(s, part, xy[in_part], pts_g, in_part[:n], height, conf)
        if fit is None:
            continue
        fp, corner_m2 = fit
        inferred = float((swept & part).sum() * grid.cell**2) + corner_m2
        share, counted_m = perimeter_share(fp.polygon, pts_g[:, :2], walls, 1.5 * grid.cell)
        out.append((fp, {"observed_share": share, "perimeter_counted_m": counted_m, "back_inferred": bool(inferred > 0.1 * part.sum() * grid.cell**2),
                         "inferred_area_m2": inferred, "enclosed_area_m2": float((enclosed & part).sum() * grid.cell**2),
                         "observed_area_m2": float((observed & part).sum() * grid.cell**2), "surface_points": int(in_part[:n].sum()),
                         "fragments": len(members), "top_seen": seen_top}))
    return out


def disc_footprint(disc: tuple[tuple[float, float], float, float], pts_g: np.ndarray, observed: np.ndarray, walls: list[Wall], grid: Grid,
                   conf: ObstaclesConfig) -> tuple[Footprint, dict]:
    """The cylinder of an obstacle whose side points ``pts_g`` (P, 3; m) lie on the arc ``disc`` (centre, radius, arc
    seen in deg; :func:`arc_disc`), and its record: the shape, not a sweep, gives its back, inferred where the arc
    seen is shorter than ``conf.min_disc_span_deg_seen``."""
    from teacher_drake.world.scene_geometry import disc_polygon

    (cx, cy), radius, span = disc
    fp = Footprint("cylinder", disc_polygon((cx, cy), radius, DISC_SEGMENTS), float(np.percentile(pts_g[:, 2], 97)), center=(cx, cy), radius=radius)
    share, counted_m = perimeter_share(fp.polygon, pts_g[:, :2], walls, 1.5 * grid.cell)
    area = np.pi * radius**2
    return fp, {"observed_share": share, "perimeter_counted_m": counted_m, "back_inferred": bool(span < conf.min_disc_span_deg_seen),
                "inferred_area_m2": float(area * max(0.0, 1 - span / 360.0)), "enclosed_area_m2": 0.0,
                "observed_area_m2": float(observed.sum() * grid.cell**2), "surface_points": int(len(pts_g))}


def obstacle_cells(observed: np.ndarray, swept: np.ndarray, pts_g: np.ndarray, grid: Grid, conf: ObstaclesConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(enclosed, swept, cells) grid masks of one obstacle: the unknown cells its observed columns enclose, the cells
    swept behind its faces beyond them, and all its cells (observed, enclosed and swept, holes filled).

    Faces that enclose an area (two sides of a box, an arc of a drum; ``pts_g`` (P, 3) at least
    ``conf.enclosing_width_m`` wide both ways) bound it: the fill stays within their hull, and those cells are
    enclosed by what was seen. A single face bounds nothing: behind it the fill goes up to max_fill_m, and only there
    is the back inferred.
    """
    enclosed = fill_holes(observed.astype(np.uint8)).astype(bool) & ~observed
    swept = swept & ~observed & ~enclosed
    if len(pts_g) >= 3 and min(cv2.minAreaRect(pts_g[:, :2].astype(np.float32))[1]) >= conf.enclosing_width_m:
        hull_mask = grid.rasterize(convex_hull(pts_g[:, :2]))
        enclosed |= swept & cv2.dilate(hull_mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        swept = np.zeros_like(swept)
    cells = fill_holes((observed | enclosed | swept).astype(np.uint8)).astype(bool)
    enclosed |= cells & ~observed & ~swept
    return enclosed, swept, cells


def seen_parts(cells: np.ndarray, rows: np.ndarray, cols: np.ndarray, grid: Grid, conf: ObstaclesConfig) -> list[np.ndarray]:
    """An obstacle's cells (grid mask) cut into convex parts (:func:`convex_parts`), each holding at least 3 and a tenth
    of its surface points (at grid cells ``rows``, ``cols``): a part with (almost) no surface point is a piece of the
    fill the cut split off, and goes back to the nearest part that was seen."""
    parts = [p for p in convex_parts(cells, grid.cell, conf.dense_min_split_m) if p.any()]
    n_seen = [int(p[rows, cols].sum()) for p in parts]
    seen = [k for k, n in enumerate(n_seen) if n >= max(3, 0.1 * len(rows))]
    if seen:
        centres = [np.argwhere(parts[k]).mean(axis=0) for k in seen]
        for k, p in enumerate(parts):
            if k not in seen:
                target = seen[int(np.argmin([np.linalg.norm(np.argwhere(p).mean(axis=0) - q) for q in centres]))]
                parts[target] = parts[target] | p
        parts = [parts[k] for k in seen]
    return parts


def part_footprint(s: Surface, part: np.ndarray, xy: np.ndarray, pts_g: np.ndarray, on_part: np.ndarray, height: float,
                   conf: ObstaclesConfig) -> tuple[Footprint, float] | None:
    """The footprint of one convex part (grid mask ``part``; ``xy`` (Q, 2) its surface points and cell centres, m) at
    ``height``, moved in onto its side-face points (the obstacle's ``pts_g`` (P, 3) on the part, ``on_part``, below the
    top), and the area of its corner that comes from its shape, m^2: a prism whose faces lie on a box is that box where
    no ray saw it empty (:func:`choose_box`), and the box's corner beyond the part's cells, like a disc's back, is
    inferred (0 otherwise). None when the part's points have no area."""
    fit = fit_part(xy, pts_g, False, height)
    if not fit:
        return None
    fp = replace(fit[0], height=height)
    faces = on_part & (pts_g[:, 2] < height - 2 * s.voxel)
    box = box_on_faces(pts_g[faces, :2], pts_g[on_part, :2]) if fp.shape == "prism" else None
    if box is None:
        return fit_to_faces(fp, pts_g[faces, :2], conf), 0.0
    seen_free = seen_free_below(s.free3, s.zc, height, conf.dense_min_height_m, s.voxel)
    fp = choose_box(fp, replace(box, height=height), pts_g[faces, :2], seen_free, s.grid, conf)
    return fp, (float((s.grid.rasterize(fp.polygon) & ~part).sum() * s.grid.cell**2) if fp.shape == "box" else 0.0)


def boundary_share(region: np.ndarray, seen_xy: np.ndarray, grid: Grid) -> float:
    """Observed share of the navigable boundary: the region's edge cells next to (within 2 cells of) an observed
    surface point (M, 2; wall or obstacle, m) rather than to space nobody saw."""
    surface_cols = np.zeros(grid.shape, np.uint8)
    surface_cols[grid.cells(seen_xy)] = 1
    surface_near = cv2.dilate(surface_cols, np.ones((5, 5), np.uint8)).astype(bool)
    edge = region & ~cv2.erode(region.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return float(surface_near[edge].mean()) if edge.any() else 0.0


def column_supported(ijk: np.ndarray, z: np.ndarray, min_column_voxels: int, voxel_m: float) -> np.ndarray:
    """Mask (M,) of one obstacle's surface points that its footprint may rest on: those whose voxel column holds at
    least ``min_column_voxels`` of its points, and those in its top two voxel layers.

    A side face seen by the cameras stacks occupied voxels in every column it crosses; a top seen from above is one
    voxel thick but lies within ``2 * voxel_m`` of the top (the 97th percentile of ``z``). A stray hit at the foot of
    a face (depth bled from the floor onto the face's edge) sits alone in a column beyond the face and would pull the
    convex hull out; it is dropped. When fewer than 3 points would be left, all are kept (no footprint rests on less).

    Args:
        ijk: (M, 3) voxel indices (x, y, z) of the obstacle's occupied voxels, one surface point each.
        z: (M,) the points' heights, m. voxel_m: voxel edge, m.
    """
    _, column, count = np.unique(ijk[:, :2], axis=0, return_inverse=True, return_counts=True)
    keep = (count[column.reshape(-1)] >= min_column_voxels) | (z >= np.percentile(z, 97) - 2 * voxel_m)
    return keep if keep.sum() >= 3 else np.ones(len(z), bool)

"""Exact 2-D geometry of a scene's footprints (pure numpy): polygons, rays, distances, free space.

Every obstacle is a vertical prism standing on the floor, so in the W x-y plane
it is a disc or a convex polygon and the 3-D queries the world needs reduce to
exact 2-D ones against these footprints (tested against Drake's SceneGraph
queries as the reference):

- ray casts from a point (nearest static hit per bearing),
- signed distance from a point (and so from a disc) to the obstacles,
- line-of-sight between two points,
- an occupancy grid of the free space (inside the boundary, outside obstacles).

Units are metres and radians, positions in W.

The world asks for the signed distance of one to three points several times per physics
step (the robot, the human's probes), so ``Footprints.signed_distance`` is a compiled kernel
(``_signed_distance_kernel``, numba) with the same arithmetic in the same order as the
vectorised numpy version, ``signed_distance_reference``, which the tests hold it to.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numba
import numpy as np

from teacher_drake.world.scene import Obstacle, Scene

_CHUNK = 2048
"""Points per vectorised batch (bounds the (points x edges) temporaries)."""
CYLINDER_SEGMENTS = 32
"""Polygon edges used to draw or mesh a disc footprint (queries use the exact disc)."""


def box_corners(center: tuple[float, float], size: tuple[float, float], yaw: float) -> np.ndarray:
    """(4, 2) corners, counter-clockwise, of a box footprint centred at ``center`` rotated by ``yaw``, m."""
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = np.cos(yaw), np.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center, float)


def disc_polygon(center: tuple[float, float], radius: float, segments: int = CYLINDER_SEGMENTS) -> np.ndarray:
    """(segments, 2) counter-clockwise polygon inscribed in the disc, m."""
    t = np.arange(segments) * 2.0 * np.pi / segments
    return np.asarray(center, float) + radius * np.column_stack([np.cos(t), np.sin(t)])


def footprint_polygon(ob: Obstacle, segments: int = CYLINDER_SEGMENTS) -> np.ndarray:
    """(K, 2) counter-clockwise footprint polygon of ``ob`` in W, m (a disc is inscribed with ``segments`` edges)."""
    if ob.shape == "cylinder":
        return disc_polygon(ob.center, ob.radius, segments)
    if ob.shape == "box":
        return box_corners(ob.center, ob.size, ob.yaw)
    return np.asarray(ob.vertices, float)


def polygon_area(poly: np.ndarray) -> float:
    """Signed area of a polygon (K, 2), m^2 (positive when counter-clockwise)."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def is_convex_ccw(poly: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether ``poly`` (K >= 3, 2) is a strictly convex counter-clockwise polygon."""
    if len(poly) < 3:
        return False
    e = np.roll(poly, -1, axis=0) - poly
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    return bool(np.all(cross > tol))


@dataclass(frozen=True)
class Footprints:
    """The static obstacles of a scene as exact discs and convex polygons in W, ready for vectorised queries."""

    disc_centers: np.ndarray
    """(Nd, 2) disc centres, m."""
    disc_radii: np.ndarray
    """(Nd,) disc radii, m."""
    seg_a: np.ndarray
    """(Ns, 2) start points of every polygon edge (polygons one after another, CCW), m."""
    seg_b: np.ndarray
    """(Ns, 2) end points of every polygon edge, m."""
    poly_start: np.ndarray
    """(Np,) index of each polygon's first edge in ``seg_a``."""
    boundary: np.ndarray
    """(Kb, 2) navigable region, CCW, m."""

    @classmethod
    def from_scene(cls, scene: Scene) -> Footprints:
        discs = [ob for ob in scene.obstacles if ob.shape == "cylinder"]
        polys = [footprint_polygon(ob) for ob in scene.obstacles if ob.shape != "cylinder"]
        return cls(
            disc_centers=np.array([ob.center for ob in discs], float).reshape(-1, 2),
            disc_radii=np.array([ob.radius for ob in discs], float),
            seg_a=np.concatenate(polys) if polys else np.zeros((0, 2)),
            seg_b=np.concatenate([np.roll(p, -1, axis=0) for p in polys]) if polys else np.zeros((0, 2)),
            poly_start=np.cumsum([0] + [len(p) for p in polys[:-1]]).astype(int) if polys else np.zeros(0, int),
            boundary=np.asarray(scene.boundary, float),
        )

    def _inside_polygons(self, points: np.ndarray) -> np.ndarray:
        """(M, Np) bool: point inside (or on) each convex polygon."""
        e = self.seg_b - self.seg_a
        r = points[:, None, :] - self.seg_a[None, :, :]
        cross = e[None, :, 0] * r[..., 1] - e[None, :, 1] * r[..., 0]
        return np.minimum.reduceat(cross, self.poly_start, axis=1) >= 0.0

    def ray_ranges(self, p: np.ndarray, angles: np.ndarray, max_range: float = np.inf) -> np.ndarray:
        """Distance from ``p`` (2,) along each world angle in ``angles`` (N,) rad to the first obstacle surface, m.

        ``inf`` where nothing is hit within ``max_range``. A ray starting inside
        an obstacle reports 0. The boundary is not an obstacle (walls are). Compiled
        (``_ray_ranges_kernel``); ``ray_ranges_reference`` is the numpy version it is tested against.
        """
        p = np.asarray(p, float).reshape(2)
        angles = np.asarray(angles, float).reshape(-1)
        cos_a, sin_a = np.cos(angles), np.sin(angles)
        # d . (p - c) per ray and disc by the reference's own matmul (BLAS rounds it its own way; the rest is elementwise)
        along = np.column_stack([cos_a, sin_a]) @ (p - self._discs_c).T if len(self._radii_c) else np.zeros((angles.shape[0], 0))
        out = np.empty(angles.shape[0])
        _ray_ranges_kernel(p[0], p[1], cos_a, sin_a, np.ascontiguousarray(along), float(max_range), self._discs_c, self._radii_c, self._seg_a_c, self._seg_b_c, self._poly_end, out)
        return out

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance from each point (M, 2) to the nearest obstacle surface, m (negative inside); inf if none."""
        points = np.ascontiguousarray(np.atleast_2d(np.asarray(points, float)))
        out = np.empty(points.shape[0])
        _signed_distance_kernel(points, self._discs_c, self._radii_c, self._seg_a_c, self._seg_b_c, self._poly_end, out)
        return out

    def __post_init__(self) -> None:
        # Contiguous float64 copies for the compiled kernel, and each polygon's end edge.
        object.__setattr__(self, "_discs_c", np.ascontiguousarray(self.disc_centers, dtype=np.float64).reshape(-1, 2))
        object.__setattr__(self, "_radii_c", np.ascontiguousarray(self.disc_radii, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "_seg_a_c", np.ascontiguousarray(self.seg_a, dtype=np.float64).reshape(-1, 2))
        object.__setattr__(self, "_seg_b_c", np.ascontiguousarray(self.seg_b, dtype=np.float64).reshape(-1, 2))
        starts = np.asarray(self.poly_start, dtype=np.int64)
        ends = np.append(starts[1:], len(self.seg_a)) if starts.size else np.zeros(0)
        object.__setattr__(self, "_poly_end", ends.astype(np.int64))

    def segment_clear(self, p: np.ndarray, q: np.ndarray, clearance: float = 0.0) -> bool:
        """Whether the segment p->q (each (2,), m) stays farther than ``clearance`` from every obstacle."""
        p, q = np.asarray(p, float), np.asarray(q, float)
        length = float(np.linalg.norm(q - p))
        if length < 1e-12:
            return bool(self.signed_distance(p[None, :])[0] > clearance)
        if clearance <= 0.0:
            hit = self.ray_ranges(p, np.array([np.arctan2(*(q - p)[::-1])]))[0]
            return bool(hit > length)
        n = max(2, int(np.ceil(length / (0.5 * clearance))) + 1)
        pts = p + np.linspace(0.0, 1.0, n)[:, None] * (q - p)
        return bool(np.all(self.signed_distance(pts) > clearance))

    def inside_boundary(self, points: np.ndarray) -> np.ndarray:
        """(M,) bool: points (M, 2) inside the navigable boundary polygon (even-odd rule)."""
        return points_in_polygon(self.boundary, np.atleast_2d(points))

    def boundary_distance(self, points: np.ndarray) -> np.ndarray:
        """(M,) unsigned distance from points (M, 2) to the boundary polygon's edges, m."""
        points = np.atleast_2d(np.asarray(points, float))
        a = self.boundary
        b = np.roll(a, -1, axis=0)
        return np.concatenate([point_segment_distance(points[i : i + _CHUNK], a, b).min(axis=1) for i in range(0, len(points), _CHUNK)])

    def free_grid(self, resolution: float, clearance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Occupancy of the free space: (xs (nx,), ys (ny,), free (ny, nx) bool).

        A cell centre is free if it lies inside the boundary, at least
        ``clearance`` from its edges and farther than ``clearance`` from every obstacle.
        """
        lo = self.boundary.min(axis=0)
        hi = self.boundary.max(axis=0)
        xs = np.arange(lo[0] + 0.5 * resolution, hi[0], resolution)
        ys = np.arange(lo[1] + 0.5 * resolution, hi[1], resolution)
        gx, gy = np.meshgrid(xs, ys)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        free = self.inside_boundary(pts) & (self.boundary_distance(pts) >= clearance) & (self.signed_distance(pts) > clearance)
        return xs, ys, free.reshape(gy.shape)


def ray_ranges_reference(footprints: Footprints, p: np.ndarray, angles: np.ndarray, max_range: float = np.inf) -> np.ndarray:
    """``Footprints.ray_ranges`` in vectorised numpy: the clear version the compiled kernel is tested against."""
    f = footprints
    p = np.asarray(p, float)
    d = np.column_stack([np.cos(angles), np.sin(angles)])
    best = np.full(len(angles), np.inf)
    if len(f.disc_radii):
        m = p - f.disc_centers
        b = d @ m.T
        c = np.einsum("ij,ij->i", m, m) - f.disc_radii**2
        disc = b * b - c[None, :]
        sq = np.sqrt(np.maximum(disc, 0.0))
        t = -b - sq
        t = np.where(c[None, :] <= 0.0, 0.0, t)
        t = np.where((disc >= 0.0) & (t >= 0.0), t, np.inf)
        best = np.minimum(best, t.min(axis=1))
    if len(f.seg_a):
        e = f.seg_b - f.seg_a
        w = f.seg_a - p
        denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[None, :, 0] * e[None, :, 1] - w[None, :, 1] * e[None, :, 0]) / denom
            s = (w[None, :, 0] * d[:, None, 1] - w[None, :, 1] * d[:, None, 0]) / denom
        hit = (np.abs(denom) > 1e-12) & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
        best = np.minimum(best, np.where(hit, t, np.inf).min(axis=1))
        if np.any(f._inside_polygons(p[None, :])):
            best[:] = 0.0
    return np.where(best <= max_range, best, np.inf)


def signed_distance_reference(footprints: Footprints, points: np.ndarray) -> np.ndarray:
    """``Footprints.signed_distance`` in vectorised numpy: the clear version the compiled kernel is tested against."""
    points = np.atleast_2d(np.asarray(points, float))
    if len(points) > _CHUNK:
        return np.concatenate([signed_distance_reference(footprints, points[i : i + _CHUNK]) for i in range(0, len(points), _CHUNK)])
    best = np.full(len(points), np.inf)
    if len(footprints.disc_radii):
        dist = np.linalg.norm(points[:, None, :] - footprints.disc_centers[None, :, :], axis=-1) - footprints.disc_radii[None, :]
        best = np.minimum(best, dist.min(axis=1))
    if len(footprints.seg_a):
        d = np.minimum.reduceat(point_segment_distance(points, footprints.seg_a, footprints.seg_b), footprints.poly_start, axis=1)
        best = np.minimum(best, np.where(footprints._inside_polygons(points), -d, d).min(axis=1))
    return best


@numba.njit(cache=True)
def _signed_distance_kernel(points, discs, radii, seg_a, seg_b, poly_end, out):
    """out[m] = signed distance of points[m] to the nearest disc or convex polygon (``signed_distance_reference``'s
    operations, in its order: disc |p - c| - r; per polygon the smallest point-segment distance, negated when every
    edge has the point on its left or on it)."""
    for m in range(points.shape[0]):
        px = points[m, 0]
        py = points[m, 1]
        best = np.inf
        for k in range(discs.shape[0]):
            dx = px - discs[k, 0]
            dy = py - discs[k, 1]
            dist = math.sqrt(dx * dx + dy * dy) - radii[k]
            if dist < best:
                best = dist
        start = 0
        for poly in range(poly_end.shape[0]):
            stop = poly_end[poly]
            d_min = np.inf
            cross_min = np.inf
            for s in range(start, stop):
                ax = seg_a[s, 0]
                ay = seg_a[s, 1]
                ex = seg_b[s, 0] - ax
                ey = seg_b[s, 1] - ay
                rx = px - ax
                ry = py - ay
                t = (rx * ex + ry * ey) / max(ex * ex + ey * ey, 1e-300)
                t = min(max(t, 0.0), 1.0)
                qx = rx - t * ex
                qy = ry - t * ey
                d = math.sqrt(qx * qx + qy * qy)
                if d < d_min:
                    d_min = d
                cross = ex * ry - ey * rx
                if cross < cross_min:
                    cross_min = cross
            signed = -d_min if cross_min >= 0.0 else d_min
            if signed < best:
                best = signed
            start = stop
        out[m] = best


@numba.njit(cache=True)
def _ray_ranges_kernel(px, py, cos_a, sin_a, along, max_range, discs, radii, seg_a, seg_b, poly_end, out):
    """out[i] = distance along (cos_a[i], sin_a[i]) from (px, py) to the first disc or polygon edge (inf: none within
    ``max_range``; 0 for every ray from inside a polygon, or from inside a disc for that disc): ``ray_ranges_reference``."""
    inside = False
    start = 0
    for poly in range(poly_end.shape[0]):
        stop = poly_end[poly]
        cross_min = np.inf
        for s in range(start, stop):
            ex = seg_b[s, 0] - seg_a[s, 0]
            ey = seg_b[s, 1] - seg_a[s, 1]
            cross = ex * (py - seg_a[s, 1]) - ey * (px - seg_a[s, 0])
            if cross < cross_min:
                cross_min = cross
        if stop > start and cross_min >= 0.0:
            inside = True
        start = stop
    for i in range(cos_a.shape[0]):
        d0 = cos_a[i]
        d1 = sin_a[i]
        best = np.inf
        for k in range(discs.shape[0]):
            m0 = px - discs[k, 0]
            m1 = py - discs[k, 1]
            b = along[i, k]
            c = (m0 * m0 + m1 * m1) - radii[k] ** 2
            disc = b * b - c
            t = -b - math.sqrt(max(disc, 0.0))
            if c <= 0.0:
                t = 0.0
            if disc >= 0.0 and t >= 0.0 and t < best:
                best = t
        for s in range(seg_a.shape[0]):
            ex = seg_b[s, 0] - seg_a[s, 0]
            ey = seg_b[s, 1] - seg_a[s, 1]
            w0 = seg_a[s, 0] - px
            w1 = seg_a[s, 1] - py
            denom = d0 * ey - d1 * ex
            if abs(denom) > 1e-12:
                t = (w0 * ey - w1 * ex) / denom
                u = (w0 * d1 - w1 * d0) / denom
                if t >= 0.0 and u >= 0.0 and u <= 1.0 and t < best:
                    best = t
        if inside and seg_a.shape[0] > 0:
            best = 0.0
        out[i] = best if best <= max_range else np.inf


def points_in_polygon(poly: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(M,) bool: points (M, 2) inside the simple polygon ``poly`` (K, 2) by the even-odd rule."""
    x, y = points[:, 0:1], points[:, 1:2]
    a = poly[None, :, :]
    b = np.roll(poly, -1, axis=0)[None, :, :]
    crosses = (a[..., 1] > y) != (b[..., 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[..., 0] + (y - a[..., 1]) * (b[..., 0] - a[..., 0]) / (b[..., 1] - a[..., 1])
    return (np.sum(crosses & (x < x_at), axis=1) % 2) == 1


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, S) distance from each point to each segment a->b, m."""
    e = b - a
    r = points[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("msk,sk->ms", r, e) / np.maximum(np.einsum("sk,sk->s", e, e), 1e-300), 0.0, 1.0)
    return np.linalg.norm(r - t[..., None] * e[None, :, :], axis=-1)


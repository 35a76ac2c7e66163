"""Ellipse primitives of a scene's static geometry and exact point-to-ellipse distances (pure numpy).

A Gaussian splat represents a scene as many small ellipsoids; here every obstacle
footprint is covered by ellipses in the W x-y plane:

- a disc footprint is one circle, exactly;
- a box or convex-prism footprint is cut, in the frame of its minimum-area bounding
  rectangle, into a grid of equal cells no longer than ``max_piece_m`` on either side;
  each non-empty cell's part of the footprint (a convex polygon) gets the
  minimum-area ellipse of its bounding rectangle in that frame, the ellipse through the
  rectangle's corners with semi-axes sqrt(2) times its half sides. That ellipse contains
  the rectangle, so the cell's part, so the union covers the footprint exactly (no point
  outside). For a box every cell is a rectangle, its ellipse is the minimum-area one, and
  the cover reaches at most (sqrt(2) - 1) / 2 * max_piece_m (0.083 m at 0.4 m) beyond the
  footprint. A cell cut by a slanted prism edge takes instead the enclosing ellipse of its
  vertices (``enclosing_ellipse``) when that is smaller; containment stays exact, and the
  reach beyond a slanted edge is not bounded as tightly (0.077 m on the tests' hexagon).

An obstacle's optional OBJ mesh is only its look; its footprint prism is what the robot
collides with, so the footprint is what is covered. The third (vertical) axis of a splat
ellipsoid is dropped: every obstacle is a prism standing on the floor and the world's
collisions are 2-D footprint distances, so an obstacle's height never changes a distance
to the robot.

Distances follow Eberly's robust method ("Distance from a Point to an Ellipse", 2013):
in the ellipse's own frame, the closest point of the first quadrant is the root of a
monotone function, found by bisection to machine precision. Units m, frame W.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teacher_drake.world.scene import Obstacle, Scene
from teacher_drake.world.scene_geometry import box_corners, footprint_polygon, polygon_area

MAX_PIECE_M = 0.4
"""Default longest cell side when cutting a polygon footprint, m."""
_BISECTIONS = 64
"""Bisection steps of Eberly's root (the bracket is shorter than 2^64 ulps after them)."""


@dataclass(frozen=True)
class Ellipses:
    """E ellipses in the W x-y plane."""

    centers: np.ndarray
    """(E, 2) centres in W, m."""
    yaws: np.ndarray
    """(E,) rotation of each ellipse's first axis from +x_W, rad."""
    axes: np.ndarray
    """(E, 2) semi-axes along the ellipse's first and second axis, m (> 0)."""
    owner: np.ndarray
    """(E,) index of the scene obstacle each ellipse covers (-1: not a scene obstacle, e.g. the human)."""

    def __post_init__(self) -> None:
        n = len(self.yaws)
        if np.shape(self.centers) != (n, 2) or np.shape(self.axes) != (n, 2) or np.shape(self.owner) != (n,):
            raise ValueError(f"Ellipses: centers (E, 2), yaws (E,), axes (E, 2), owner (E,) must agree, got "
                             f"{np.shape(self.centers)}, {np.shape(self.yaws)}, {np.shape(self.axes)}, {np.shape(self.owner)}")
        if n and not np.all(np.asarray(self.axes) > 0.0):
            raise ValueError("Ellipses: every semi-axis must be > 0")

    def __len__(self) -> int:
        return len(self.yaws)

    def take(self, index: np.ndarray) -> Ellipses:
        """The ellipses selected by ``index`` (integer or boolean array)."""
        return Ellipses(self.centers[index], self.yaws[index], self.axes[index], self.owner[index])

    @staticmethod
    def concat(parts: list[Ellipses]) -> Ellipses:
        return Ellipses(
            np.concatenate([p.centers for p in parts]).reshape(-1, 2),
            np.concatenate([p.yaws for p in parts]),
            np.concatenate([p.axes for p in parts]).reshape(-1, 2),
            np.concatenate([p.owner for p in parts]).astype(int),
        )

    @staticmethod
    def circles(centers: np.ndarray, radii: np.ndarray, owner: int = -1) -> Ellipses:
        """Circles of ``radii`` (n,) at ``centers`` (n, 2), m."""
        centers = np.asarray(centers, float).reshape(-1, 2)
        radii = np.broadcast_to(np.asarray(radii, float), (len(centers),))
        return Ellipses(centers, np.zeros(len(centers)), np.column_stack([radii, radii]), np.full(len(centers), owner, int))

    def contains(self, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """(M, E) bool: point (M, 2) inside (or within ``tol`` m of) each ellipse."""
        d = ellipse_distance(np.asarray(points, float)[:, None, :], self).d
        return d <= tol


def min_area_rectangle(poly: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The minimum-area bounding rectangle of convex polygon ``poly`` (K, 2): (yaw rad, lo (2,), hi (2,)).

    ``lo``/``hi`` bound the polygon in the rectangle's frame (x along ``yaw``); one rectangle side lies on a
    polygon edge (rotating calipers: the minimum always has a side on an edge).
    """
    edges = np.roll(poly, -1, axis=0) - poly
    best = None
    for e in edges:
        if np.hypot(*e) < 1e-12:
            continue
        yaw = float(np.arctan2(e[1], e[0]))
        local = poly @ _rotation(yaw)
        lo, hi = local.min(axis=0), local.max(axis=0)
        area = float(np.prod(hi - lo))
        if best is None or area < best[0] - 1e-12:
            best = (area, yaw, lo, hi)
    if best is None:
        raise ValueError("min_area_rectangle: polygon has no edge of positive length")
    return best[1], best[2], best[3]


def _rotation(yaw: float) -> np.ndarray:
    """2x2 R with columns the frame's axes in W; ``p_W @ R`` gives frame coordinates, ``p_F @ R.T`` world ones."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def clip_convex(poly: np.ndarray, axis: int, value: float, keep_below: bool) -> np.ndarray:
    """Convex polygon (K, 2) cut by the line ``p[axis] = value``, keeping the side ``p[axis] <= value`` (or >=)."""
    sign = 1.0 if keep_below else -1.0
    f = sign * (value - poly[:, axis])
    out = []
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if f[i] >= 0.0:
            out.append(poly[i])
        if (f[i] >= 0.0) != (f[j] >= 0.0):
            t = f[i] / (f[i] - f[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out).reshape(-1, 2)


def cover_polygon(poly: np.ndarray, max_piece_m: float = MAX_PIECE_M, owner: int = -1) -> Ellipses:
    """Ellipses whose union covers convex polygon ``poly`` (K, 2) in W (module docstring: the fit)."""
    if not max_piece_m > 0.0:
        raise ValueError(f"max_piece_m must be > 0, got {max_piece_m}")
    yaw, lo, hi = min_area_rectangle(poly)
    R = _rotation(yaw)
    local = poly @ R
    n = np.maximum(1, np.ceil((hi - lo) / max_piece_m - 1e-9).astype(int))
    xs = np.linspace(lo[0], hi[0], n[0] + 1)
    ys = np.linspace(lo[1], hi[1], n[1] + 1)
    centers, yaws, axes = [], [], []
    for i in range(n[0]):
        strip = clip_convex(clip_convex(local, 0, xs[i], False), 0, xs[i + 1], True)
        for j in range(n[1]):
            piece = clip_convex(clip_convex(strip, 1, ys[j], False), 1, ys[j + 1], True) if len(strip) else strip
            if len(piece) < 3:
                continue
            plo, phi = piece.min(axis=0), piece.max(axis=0)
            half = 0.5 * (phi - plo)
            if np.any(half <= 1e-12):
                continue  # a sliver of zero area: covered by its neighbours' ellipses
            center, piece_yaw, ax = (0.5 * (plo + phi)) @ R.T, yaw, np.sqrt(2.0) * half
            if abs(polygon_area(piece)) < 4.0 * half[0] * half[1] * (1.0 - 1e-9):
                # not a rectangle (a slanted edge cuts the cell): the enclosing ellipse of its vertices is smaller
                c2, yaw2, ax2 = enclosing_ellipse(piece @ R.T)
                if ax2[0] * ax2[1] < ax[0] * ax[1]:
                    center, piece_yaw, ax = c2, yaw2, ax2
            centers.append(center)
            yaws.append(piece_yaw)
            axes.append(ax)
    k = len(centers)
    return Ellipses(np.array(centers).reshape(-1, 2), np.array(yaws, float), np.array(axes).reshape(-1, 2), np.full(k, owner, int))


def enclosing_ellipse(points: np.ndarray, iterations: int = 500, tol: float = 1e-7) -> tuple[np.ndarray, float, np.ndarray]:
    """An ellipse containing ``points`` (n >= 3, 2), near the minimum-area one: (centre (2,), yaw rad, semi-axes (2,)).

    Khachiyan's algorithm for the minimum-volume enclosing ellipsoid, stopped after ``iterations`` or when the
    weights move less than ``tol``, then scaled so that the farthest point lies exactly on it: containment holds
    whatever the iteration count, only the area approaches the minimum.
    """
    P = np.asarray(points, float)
    Q = np.vstack([P.T, np.ones(len(P))])
    u = np.full(len(P), 1.0 / len(P))
    for _ in range(iterations):
        M = np.einsum("in,ij,jn->n", Q, np.linalg.inv((Q * u) @ Q.T), Q)
        j = int(np.argmax(M))
        step = (M[j] - 3.0) / (3.0 * (M[j] - 1.0))
        new = (1.0 - step) * u
        new[j] += step
        done = np.linalg.norm(new - u) < tol
        u = new
        if done:
            break
    c = P.T @ u
    A = np.linalg.inv((P.T * u) @ P - np.outer(c, c)) / 2.0
    rel = P - c
    A = A * np.max(np.einsum("ni,ij,nj->n", rel, A, rel))**-1
    eigval, eigvec = np.linalg.eigh(A)
    return c, float(np.arctan2(eigvec[1, 0], eigvec[0, 0])), 1.0 / np.sqrt(eigval)


def cover_obstacle(ob: Obstacle, max_piece_m: float = MAX_PIECE_M, owner: int = -1) -> Ellipses:
    """Ellipses covering ``ob``'s footprint: one exact circle for a disc, ``cover_polygon`` otherwise."""
    if ob.shape == "cylinder":
        return Ellipses.circles(np.array([ob.center]), np.array([ob.radius]), owner)
    poly = box_corners(ob.center, ob.size, ob.yaw) if ob.shape == "box" else footprint_polygon(ob)
    return cover_polygon(np.asarray(poly, float), max_piece_m, owner)


def cover_scene(scene: Scene, max_piece_m: float = MAX_PIECE_M) -> Ellipses:
    """Ellipses covering every obstacle footprint of ``scene`` (``owner`` = obstacle index)."""
    parts = [cover_obstacle(ob, max_piece_m, i) for i, ob in enumerate(scene.obstacles)]
    return Ellipses.concat(parts) if parts else Ellipses(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0, int))


@dataclass(frozen=True)
class EllipseDistance:
    """Signed distance from points to ellipses and its first two derivatives (shapes broadcast as given)."""

    d: np.ndarray
    """Signed distance, m (negative inside)."""
    normal: np.ndarray
    """(..., 2) outward unit normal at the closest boundary point, W: the gradient of ``d`` in the point."""
    curvature: np.ndarray
    """Curvature of the ellipse at the closest point, 1/m (> 0)."""

    @property
    def tangent(self) -> np.ndarray:
        """(..., 2) unit tangent at the closest point (normal turned by +90 deg)."""
        return np.stack([-self.normal[..., 1], self.normal[..., 0]], axis=-1)

    def hessian(self) -> np.ndarray:
        """(..., 2, 2) Hessian of ``d`` in the point: kappa / (1 + kappa d) t t^T (valid off the medial axis)."""
        t = self.tangent
        scale = self.curvature / np.maximum(1.0 + self.curvature * self.d, 1e-9)
        return scale[..., None, None] * t[..., :, None] * t[..., None, :]


def ellipse_distance(points: np.ndarray, ellipses: Ellipses) -> EllipseDistance:
    """Signed distance from ``points`` (..., 2) to ``ellipses`` (broadcast against (E,)), with normal and curvature."""
    points = np.asarray(points, float)
    c, s = np.cos(ellipses.yaws), np.sin(ellipses.yaws)
    rel = points - ellipses.centers
    y0 = c * rel[..., 0] + s * rel[..., 1]
    y1 = -s * rel[..., 0] + c * rel[..., 1]
    a0, a1 = ellipses.axes[:, 0], ellipses.axes[:, 1]
    swap = a1 > a0  # Eberly's form wants e0 >= e1
    e0, e1 = np.where(swap, a1, a0), np.where(swap, a0, a1)
    u0, u1 = np.where(swap, y1, y0), np.where(swap, y0, y1)
    z0, z1 = np.abs(u0), np.abs(u1)
    x0, x1 = _closest_first_quadrant(z0, z1, np.broadcast_to(e0, z0.shape), np.broadcast_to(e1, z0.shape))
    x0, x1 = np.copysign(x0, u0), np.copysign(x1, u1)
    dist = np.hypot(u0 - x0, u1 - x1)
    inside = (u0 / e0) ** 2 + (u1 / e1) ** 2 < 1.0
    d = np.where(inside, -dist, dist)
    g0, g1 = x0 / e0**2, x1 / e1**2  # gradient of the implicit form at the closest point: the outward normal
    gn = np.hypot(g0, g1)
    curvature = 1.0 / (e0**2 * e1**2 * gn**3)
    g0, g1 = g0 / gn, g1 / gn
    n0, n1 = np.where(swap, g1, g0), np.where(swap, g0, g1)
    normal = np.stack([c * n0 - s * n1, s * n0 + c * n1], axis=-1)
    return EllipseDistance(d, normal, curvature)


def _closest_first_quadrant(z0, z1, e0, e1):
    """Closest point (x0, x1) >= 0 on the ellipse (x0/e0)^2 + (x1/e1)^2 = 1 (e0 >= e1) to (z0, z1) >= 0."""
    r0 = (e0 / e1) ** 2
    n0, n1 = z0 / e0, z1 / e1
    # g(s) = (r0 n0 / (s + r0))^2 + (n1 / (s + 1))^2 - 1 is decreasing on s > -1 (for n1 > 0); its root s gives
    # x0 = r0 z0 / (s + r0), x1 = z1 / (s + 1). Bracket: [n1 - 1, |(r0 n0, n1)| - 1] (Eberly).
    lo = n1 - 1.0
    g_zero = n0**2 + n1**2 - 1.0
    hi = np.where(g_zero < 0.0, 0.0, np.hypot(r0 * n0, n1) - 1.0)
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = (r0 * n0 / (mid + r0)) ** 2 + (n1 / (mid + 1.0)) ** 2 - 1.0
        above = g > 0.0
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    s = 0.5 * (lo + hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        x0 = r0 * z0 / (s + r0)
        x1 = z1 / (s + 1.0)
    # On the minor axis (z0 = 0) the closest point is the co-vertex; on the major axis (z1 = 0) it is the
    # vertex, or, inside and near the centre, the point where the normal passes through (z0, 0).
    on_minor = z0 <= 0.0
    x0 = np.where(on_minor, 0.0, x0)
    x1 = np.where(on_minor & (z1 > 0.0), e1, x1)
    on_major = (z1 <= 0.0) & ~on_minor
    inner = on_major & (z0 * e0 < e0**2 - e1**2)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = e0**2 * z0 / (e0**2 - e1**2)
        yi = e1 * np.sqrt(np.clip(1.0 - (xi / e0) ** 2, 0.0, 1.0))
    x0 = np.where(on_major, np.where(inner, xi, e0), x0)
    x1 = np.where(on_major, np.where(inner, yi, 0.0), x1)
    centre = on_minor & (z1 <= 0.0)  # the centre itself: nearest is the co-vertex
    x1 = np.where(centre, e1, x1)
    return x0, x1

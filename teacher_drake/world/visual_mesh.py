"""Textured triangle meshes for the generated visuals: extruded footprints and floor tiles.

Pure numpy, no I/O. Every vertical prism (obstacle, human body part) is shown as
side walls plus a top cap, tiled so that one texture tile covers ``tile_m``
metres of surface: RenderEngineVtk clamps texture coordinates to [0, 1], so the
surface is cut at tile boundaries and each piece carries coordinates inside one
tile. Tiles on horizontal faces are aligned to the W grid, so the floor and
caps are continuous; tiles on walls run along the perimeter.

Triangles wind counter-clockwise seen from outside (VTK culls back faces).
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

_EPS = 1e-9


@dataclass(frozen=True)
class TexturedMesh:
    """A triangle mesh with one texture coordinate and one normal per vertex."""

    vertices: np.ndarray
    """(N, 3) positions, m, in the frame the mesh is registered in."""
    uvs: np.ndarray
    """(N, 2) texture coordinates in [0, 1]."""
    normals: np.ndarray
    """(N, 3) unit normals."""
    faces: np.ndarray
    """(M, 3) int vertex indices, counter-clockwise seen from outside."""


def merge(meshes: list[TexturedMesh]) -> TexturedMesh:
    """One mesh holding all of ``meshes``."""
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return TexturedMesh(
        vertices=np.concatenate([m.vertices for m in meshes]),
        uvs=np.concatenate([m.uvs for m in meshes]),
        normals=np.concatenate([m.normals for m in meshes]),
        faces=np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]),
    )


def _norm(v: np.ndarray) -> float:
    """|v| of a float64 vector: ``np.linalg.norm``'s own arithmetic (sqrt of v . v), without its per-call dispatch."""
    return math.sqrt(v.dot(v))


def clip_convex_to_rect(poly: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex CCW polygon (K, 2) to the box [lo, hi]; (K', 2), maybe empty."""
    out = np.asarray(poly, float)
    for axis in (0, 1):
        for bound, sign in ((lo[axis], 1.0), (hi[axis], -1.0)):
            if len(out) == 0:
                return out
            inside = sign * (out[:, axis] - bound) >= -_EPS
            nxt = np.roll(out, -1, axis=0)
            inside_next = np.roll(inside, -1)
            kept: list[np.ndarray] = []
            for p, q, pin, qin in zip(out, nxt, inside, inside_next, strict=True):
                if pin:
                    kept.append(p)
                if pin != qin:
                    t = (bound - p[axis]) / (q[axis] - p[axis])
                    kept.append(p + t * (q - p))
            out = np.array(kept).reshape(-1, 2)
    return out


def horizontal_tiles(poly: np.ndarray, z: float, tile_m: float) -> TexturedMesh:
    """Convex CCW polygon (K, 2) at height ``z`` facing +z, cut at the W-aligned tile grid."""
    poly = np.asarray(poly, float)
    verts: list[np.ndarray] = []
    uvs: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    n = 0
    i_lo, j_lo = np.floor(poly.min(axis=0) / tile_m).astype(int)
    i_hi, j_hi = np.ceil(poly.max(axis=0) / tile_m).astype(int)
    for i in range(i_lo, i_hi):
        for j in range(j_lo, j_hi):
            lo = np.array([i, j], float) * tile_m
            piece = clip_convex_to_rect(poly, lo, lo + tile_m)
            if len(piece) < 3 or _area(piece) < _EPS:
                continue
            k = len(piece)
            verts.append(np.column_stack([piece, np.full(k, z)]))
            uvs.append(np.clip((piece - lo) / tile_m, 0.0, 1.0))
            faces.append(np.array([[n, n + t, n + t + 1] for t in range(1, k - 1)]))
            n += k
    vertices = np.concatenate(verts)
    return TexturedMesh(
        vertices=vertices,
        uvs=np.concatenate(uvs),
        normals=np.tile([0.0, 0.0, 1.0], (len(vertices), 1)),
        faces=np.concatenate(faces),
    )


def side_walls(poly: np.ndarray, z0: float, z1: float, tile_m: float, *, smooth_center: np.ndarray | None = None) -> TexturedMesh:
    """Vertical walls of the CCW polygon (K, 2) from ``z0`` to ``z1``, tiled along the perimeter.

    With ``smooth_center`` the normals point radially away from it (a cylinder
    looks round), otherwise each wall has its flat outward normal.
    """
    poly = np.asarray(poly, float)
    verts: list[list[float]] = []
    uvs: list[list[float]] = []
    normals: list[np.ndarray] = []
    faces: list[list[int]] = []
    z_cuts = _cuts(z0, z1, tile_m)
    s = 0.0
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        length = _norm(b - a)
        if length < _EPS:
            continue
        d = (b - a) / length
        flat = np.array([d[1], -d[0], 0.0])
        s_cuts = _cuts(s, s + length, tile_m)
        for s_a, s_b in zip(s_cuts[:-1], s_cuts[1:], strict=True):
            k = np.floor(0.5 * (s_a + s_b) / tile_m)
            u_a, u_b = s_a / tile_m - k, s_b / tile_m - k
            p_a, p_b = a + (s_a - s) * d, a + (s_b - s) * d
            for z_a, z_b in zip(z_cuts[:-1], z_cuts[1:], strict=True):
                m = np.floor(0.5 * (z_a + z_b) / tile_m)
                v_a, v_b = z_a / tile_m - m, z_b / tile_m - m
                n = len(verts)
                verts += [[*p_a, z_a], [*p_b, z_a], [*p_b, z_b], [*p_a, z_b]]
                uvs += [[u_a, v_a], [u_b, v_a], [u_b, v_b], [u_a, v_b]]
                for p in (p_a, p_b, p_b, p_a):
                    if smooth_center is None:
                        normals.append(flat)
                    else:
                        r = p - smooth_center
                        normals.append(np.array([*(r / _norm(r)), 0.0]))
                faces += [[n, n + 1, n + 2], [n, n + 2, n + 3]]
        s += length
    return TexturedMesh(
        vertices=np.array(verts),
        uvs=np.clip(np.array(uvs), 0.0, 1.0),
        normals=np.array(normals),
        faces=np.array(faces, dtype=int),
    )


def prism(poly: np.ndarray, z0: float, z1: float, tile_m: float, *, smooth_center: np.ndarray | None = None) -> TexturedMesh:
    """Side walls plus top cap of a convex CCW footprint (K, 2) extruded from ``z0`` to ``z1``, m."""
    return merge([side_walls(poly, z0, z1, tile_m, smooth_center=smooth_center), horizontal_tiles(poly, z1, tile_m)])


def uv_sphere(center: np.ndarray, radius: float, n_lon: int = 12, n_lat: int = 8) -> TexturedMesh:
    """A low-poly sphere (few triangles keep software rendering fast), texture wrapped once around it."""
    lon = np.linspace(0.0, 2.0 * np.pi, n_lon + 1)
    lat = np.linspace(-0.5 * np.pi, 0.5 * np.pi, n_lat + 1)
    lo, la = np.meshgrid(lon, lat)
    normals = np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], axis=-1).reshape(-1, 3)
    uvs = np.stack([lo / (2.0 * np.pi), (la + 0.5 * np.pi) / np.pi], axis=-1).reshape(-1, 2)
    faces = []
    for i in range(n_lat):
        for j in range(n_lon):
            a, b = i * (n_lon + 1) + j, i * (n_lon + 1) + j + 1
            c, d = a + n_lon + 1, b + n_lon + 1
            faces += [[a, b, d], [a, d, c]]
    return TexturedMesh(vertices=np.asarray(center, float) + radius * normals, uvs=uvs, normals=normals, faces=np.array(faces, dtype=int))


def to_obj(mesh: TexturedMesh, mtl_file: str, material: str) -> str:
    """Wavefront OBJ text of ``mesh`` using ``material`` from ``mtl_file``."""
    lines = [f"mtllib {mtl_file}", f"usemtl {material}"]
    # .tolist(): Python floats and ints format as numpy's scalars do, several times faster (a human body per episode)
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices.tolist()]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in mesh.uvs.tolist()]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.normals.tolist()]
    lines += ["f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in face) for face in mesh.faces.tolist()]
    return "\n".join(lines) + "\n"


def to_mtl(material: str, color: tuple[float, float, float], texture_file: str | None) -> str:
    """MTL text for one diffuse material, ``color`` in [0, 1] multiplying the optional texture."""
    lines = [f"newmtl {material}", "Kd {:.4f} {:.4f} {:.4f}".format(*color), "Ka 0 0 0", "Ks 0 0 0", "illum 1"]
    if texture_file:
        lines.append(f"map_Kd {texture_file}")
    return "\n".join(lines) + "\n"


def _cuts(a: float, b: float, tile_m: float) -> np.ndarray:
    """a, every multiple of ``tile_m`` strictly between a and b, and b."""
    inner = np.arange(np.floor(a / tile_m) + 1, np.ceil(b / tile_m)) * tile_m
    inner = inner[(inner > a + _EPS) & (inner < b - _EPS)]
    return np.concatenate([[a], inner, [b]])


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))

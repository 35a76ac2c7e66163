"""Appearance: textured OBJ meshes for the obstacles, walls and floor, projected from the frames.

Each planar face is sampled on a texel grid in W; every texel is projected
into the registered frames that face it, occluded samples (the camera ray
passes through another prism first) are dropped, and the colour is the
per-channel median over the remaining views (a robust blend: a view that sees
a person or a specular highlight does not smear the texture). Texels no view
saw get the face's median colour. One texture atlas (PNG) per mesh, faces
stacked as rows; texture coordinates stay inside [0, 1] (RenderEngineVtk clamps).
Triangles wind counter-clockwise seen from outside.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from reconstruct.config import TextureConfig
from reconstruct.model import OPENCV_TO_COLMAP_PX


@dataclass(frozen=True)
class Face:
    """A planar face in W (m): the rectangle ``origin + a * u + b * v`` for a in [0, u_m], b in [0, v_m].

    ``polygon`` (K, 3) is the face outline inside that rectangle, counter-clockwise
    seen from the side ``normal`` points to. Texel row 0 is the top (b = v_m).
    """

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    u_m: float
    v_m: float
    normal: np.ndarray
    polygon: np.ndarray


@dataclass(frozen=True)
class Prism:
    """An occluder: convex CCW footprint (K, 2) in W extruded from z = 0 to ``height``, m."""

    footprint: np.ndarray
    height: float


def prism_faces(footprint: np.ndarray, height: float, with_top: bool = True) -> list[Face]:
    """Side faces (one per edge of the CCW footprint, outward normals) and the top face of a prism, W, m."""
    faces = []
    up = np.array([0.0, 0.0, 1.0])
    for a, b in zip(footprint, np.roll(footprint, -1, axis=0)):
        edge = np.append(b - a, 0.0)
        length = float(np.linalg.norm(edge))
        if length < 1e-6:
            continue
        u = edge / length
        a3, b3 = np.append(a, 0.0), np.append(b, 0.0)
        faces.append(Face(a3, u, up, length, height, np.cross(u, up), np.array([a3, b3, b3 + height * up, a3 + height * up])))
    if with_top:
        lo, hi = footprint.min(axis=0), footprint.max(axis=0)
        top = np.column_stack([footprint, np.full(len(footprint), height)])
        faces.append(Face(np.array([lo[0], lo[1], height]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), float(hi[0] - lo[0]), float(hi[1] - lo[1]), up, top))
    return faces


def occluded(camera: np.ndarray, targets: np.ndarray, prisms: list[Prism], skip: int = -1) -> np.ndarray:
    """Which segments camera (3,) -> target (M, 3) pass through one of ``prisms`` (except index ``skip``) before the target.

    Cyrus-Beck clipping of each segment against the prism's side half-planes; the
    segment is blocked when it is inside the footprint somewhere below the prism's top.
    """
    blocked = np.zeros(len(targets), bool)
    d = targets - camera
    seg_lo = np.minimum(targets[:, :2].min(axis=0), camera[:2])
    seg_hi = np.maximum(targets[:, :2].max(axis=0), camera[:2])
    for k, prism in enumerate(prisms):
        if k == skip or np.any(prism.footprint.min(axis=0) > seg_hi) or np.any(prism.footprint.max(axis=0) < seg_lo):
            continue
        t0 = np.zeros(len(targets))
        t1 = np.full(len(targets), 1.0 - 1e-3)  # stop just short of the target: it may lie on a face
        poly = prism.footprint
        for a, b in zip(poly, np.roll(poly, -1, axis=0)):
            n = np.array([b[1] - a[1], a[0] - b[0]])  # outward normal of a CCW edge
            num = (a - camera[:2]) @ n
            den = d[:, :2] @ n
            with np.errstate(divide="ignore", invalid="ignore"):
                t = num / den
            entering = den < 0
            leaving = den > 0
            t0 = np.where(entering, np.maximum(t0, t), t0)
            t1 = np.where(leaving, np.minimum(t1, t), t1)
            outside_parallel = (den == 0) & (num < 0)
            t1 = np.where(outside_parallel, -1.0, t1)
        lowest_z = camera[2] + np.minimum(t0 * d[:, 2], t1 * d[:, 2])  # z is linear in t
        blocked |= (t0 < t1) & (lowest_z < prism.height)
    return blocked


def _texel_points(face: Face, w: int, h: int) -> np.ndarray:
    j = (np.arange(w) + 0.5) / w * face.u_m
    i = (np.arange(h) + 0.5) / h * face.v_m
    jj, ii = np.meshgrid(j, i[::-1])
    return face.origin + jj[..., None] * face.u + ii[..., None] * face.v


def bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinearly interpolated colours (M, C) float32 of ``image`` (H, W, C) at pixels uv (M, 2) inside the image."""
    x0 = np.clip(np.floor(uv[:, 0]).astype(int), 0, image.shape[1] - 2)
    y0 = np.clip(np.floor(uv[:, 1]).astype(int), 0, image.shape[0] - 2)
    fx = (uv[:, 0] - x0)[:, None].astype(np.float32)
    fy = (uv[:, 1] - y0)[:, None].astype(np.float32)
    img = image.astype(np.float32)
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def bake_face(face: Face, texels: np.ndarray, views: list[int], model, images: list[np.ndarray], prisms: list[Prism], skip: int) -> np.ndarray:
    """Median colour (h, w, 3) uint8 BGR of a face's texel points (h, w, 3) over ``views``; NaN-free."""
    h, w = texels.shape[:2]
    pts = texels.reshape(-1, 3)
    samples = np.full((len(views), len(pts), 3), np.nan, np.float32)
    centers = model.centers
    for n, i in enumerate(views):
        uv, depth = model.project(i, pts)
        W, H = model.image_size
        ok = (depth > 0.05) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
        if prisms:
            ok &= ~occluded(centers[i], pts, prisms, skip)
        if not ok.any():
            continue
        samples[n, ok] = bilinear(images[i], uv[ok] - OPENCV_TO_COLMAP_PX)
    count = (~np.isnan(samples[:, :, 0])).sum(axis=0)
    out = np.zeros((len(pts), 3), np.float32)
    any_seen = count > 0
    if any_seen.any():
        ordered = np.sort(samples[:, any_seen], axis=0)  # NaNs sort last
        middle = ((count[any_seen] - 1) // 2)[None, :, None]
        out[any_seen] = np.take_along_axis(ordered, np.broadcast_to(middle, (1,) + ordered.shape[1:]), axis=0)[0]
        out[~any_seen] = np.median(out[any_seen], axis=0)
    return np.clip(out, 0, 255).astype(np.uint8).reshape(h, w, 3)


def choose_views(face: Face, model, max_views: int) -> list[int]:
    """The registered frames seeing the face's centre from its front, most frontal and closest first."""
    center = face.polygon.mean(axis=0)
    to_cam = model.centers - center
    dist = np.linalg.norm(to_cam, axis=1)
    cos = to_cam @ face.normal / dist
    uv, depth = (np.concatenate(a) for a in zip(*(model.project(i, center[None]) for i in range(len(to_cam)))))
    W, H = model.image_size
    ok = (cos > 0.15) & (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    return sorted(np.flatnonzero(ok).tolist(), key=lambda i: -cos[i] / dist[i])[:max_views]


def write_textured_prism(folder: Path, name: str, footprint: np.ndarray, height: float, model, images: list[np.ndarray], prisms: list[Prism], skip: int, conf: TextureConfig) -> str:
    """Write ``name.obj/.mtl/.png`` for a prism (vertices in W, m); returns the OBJ file name."""
    faces = prism_faces(footprint, height)
    patches, quads = [], []
    for face in faces:
        w = int(np.clip(face.u_m * conf.px_per_m, 4, conf.max_face_px))
        h = int(np.clip(face.v_m * conf.px_per_m, 4, conf.max_face_px))
        texels = _texel_points(face, w, h)
        patches.append(bake_face(face, texels, choose_views(face, model, conf.max_views), model, images, prisms, skip))
        quads.append(face)
    return _write_obj(folder, name, quads, patches)


def write_textured_floor(folder: Path, name: str, boundary: np.ndarray, model, images: list[np.ndarray], prisms: list[Prism], conf: TextureConfig) -> str:
    """Floor mesh over the boundary's bounding box at z = 0, textured from up to 2 * max_views evenly spread frames."""
    lo, hi = boundary.min(axis=0), boundary.max(axis=0)
    face = Face(np.array([lo[0], lo[1], 0.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), float(hi[0] - lo[0]), float(hi[1] - lo[1]), np.array([0, 0, 1.0]),
                np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]]))
    scale = min(conf.floor_px_per_m, 4 * conf.max_face_px / max(face.u_m, face.v_m))
    w, h = int(max(4, face.u_m * scale)), int(max(4, face.v_m * scale))
    n = len(model.names)
    views = np.unique(np.linspace(0, n - 1, min(n, 2 * conf.max_views)).astype(int)).tolist()
    patch = bake_face(face, _texel_points(face, w, h), views, model, images, prisms, -1)
    return _write_obj(folder, name, [face], [patch])


def _write_obj(folder: Path, name: str, faces: list[Face], patches: list[np.ndarray]) -> str:
    """Atlas of the patches stacked vertically and an OBJ with one fan of triangles per face."""
    pad = 2
    width = max(p.shape[1] for p in patches) + 2 * pad
    height = sum(p.shape[0] + 2 * pad for p in patches)
    atlas = np.zeros((height, width, 3), np.uint8)
    lines = [f"mtllib {name}.mtl", f"usemtl {name}"]
    v_lines, vt_lines, vn_lines, f_lines = [], [], [], []
    row, count = 0, 0
    for face, patch in zip(faces, patches):
        h, w = patch.shape[:2]
        atlas[row : row + h + 2 * pad, pad : pad + w] = cv2.copyMakeBorder(patch, pad, pad, 0, 0, cv2.BORDER_REPLICATE)
        top = row + pad
        vn_lines.append("vn {:.6f} {:.6f} {:.6f}".format(*face.normal))
        for p in face.polygon:
            rel = p - face.origin
            s, t = rel @ face.u / max(face.u_m, 1e-9), rel @ face.v / max(face.v_m, 1e-9)
            px, py = pad + s * w, top + (1.0 - t) * h
            v_lines.append("v {:.6f} {:.6f} {:.6f}".format(*p))
            vt_lines.append(f"vt {px / width:.6f} {1.0 - py / height:.6f}")
        k = len(face.polygon)
        n = len(vn_lines)
        for a in range(1, k - 1):
            idx = (count + 1, count + 1 + a, count + 2 + a)
            f_lines.append("f " + " ".join(f"{i}/{i}/{n}" for i in idx))
        count += k
        row += h + 2 * pad
    (folder / f"{name}.png").write_bytes(cv2.imencode(".png", atlas)[1].tobytes())
    (folder / f"{name}.mtl").write_text(f"newmtl {name}\nKd 1 1 1\nKa 0 0 0\nKs 0 0 0\nillum 1\nmap_Kd {name}.png\n")
    (folder / f"{name}.obj").write_text("\n".join(lines + v_lines + vt_lines + vn_lines + f_lines) + "\n")
    return f"{name}.obj"

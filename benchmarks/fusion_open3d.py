"""Our occupied / free / unknown fusion (reconstruct.fusion) against Open3D's scalable TSDF, on the same depth maps.

The depth maps and poses are a twin's dense stage on a room of the test family (benchmarks/reconstruct_family.py
room ids; rendered and reconstructed first when ``--keep`` holds none). Both grids use 5 cm voxels; Open3D's
``VoxelBlockGrid`` (voxel hashing; see open3d_tsdf.py) truncates at 3 voxels and extracts its surface where 3 or
more frames weighed in (its default). Measured in the true room's frame (the similarity that maps the twin's camera centres
onto the true ones):
- accuracy: each method's surface points 0.15-2 m above the floor, their distance to the nearest true surface
  (obstacle sides and tops, walls), median and 90th percentile;
- completeness: of the true obstacle side faces and walls (sampled every 2 cm, 0.15-1.2 m up), the share within
  5 cm of a surface point (both saw the same frames, so both miss what no frame saw);
- free space: of the voxels our fusion calls free, the share Open3D holds at all (a TSDF keeps only the band
  round surfaces; space farther from them is neither free nor unknown to it, and the footprints' fill and the
  observed-share gates need that distinction);
- wall time of the integration (ours: fusion.fuse, numba ray walk on one core; Open3D: its own threads).

Open3D runs under its own interpreter (``--open3d-python``, default $OPEN3D_PYTHON): ``pip install open3d-cpu``
pulls plotly, dash, flask, pandas and scikit-learn and needs the system's libusb-1.0, so it is not a dependency.

    python benchmarks/fusion_open3d.py --open3d-python /path/to/venv/bin/python            # family room 0
    python benchmarks/fusion_open3d.py --room hard4 --keep /tmp/family --open3d-python ...  # a kept family run

Prints JSON, then a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path and its own name would shadow packages: drop it.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

BAND_M = (0.15, 2.0)
"""Surface points counted for accuracy lie this high above the floor, m (the floor itself is not compared)."""
COMPLETE_M = 0.05
"""A true surface sample within this distance of a surface point is covered, m."""


def true_surface_distance(p: np.ndarray, obstacles: list[tuple[np.ndarray, float]], boundary: np.ndarray) -> np.ndarray:
    """Distance (M,) of points (M, 3) to the nearest true surface: the extruded obstacle outlines (sides and top)
    and the walls (the boundary outline, vertical), m."""
    from teacher_drake.world.scene_geometry import points_in_polygon

    def outline_distance(xy, poly):
        a, b = poly, np.roll(poly, -1, axis=0)
        ab = b - a
        t = np.clip(np.einsum("mkj,kj->mk", xy[:, None, :] - a[None], ab) / np.einsum("kj,kj->k", ab, ab), 0, 1)
        closest = a[None] + t[..., None] * ab[None]
        return np.linalg.norm(xy[:, None, :] - closest, axis=2).min(axis=1)

    best = outline_distance(p[:, :2], boundary)
    for poly, height in obstacles:
        d2 = outline_distance(p[:, :2], poly)
        within = points_in_polygon(poly, p[:, :2])
        dz = p[:, 2] - height
        d = np.where(within, np.where(dz > 0, dz, np.minimum(d2, -dz)), np.where(dz > 0, np.hypot(d2, dz), d2))
        best = np.minimum(best, d)
    return best


def true_samples(obstacles: list[tuple[np.ndarray, float]], boundary: np.ndarray, step_m: float = 0.02) -> np.ndarray:
    """Points (M, 3) every ``step_m`` along the true obstacle outlines and walls, 0.15-1.2 m up (at most each
    obstacle's height), m."""
    out = []
    for poly, top in [(poly, h) for poly, h in obstacles] + [(boundary, 1.2)]:
        for a, b in zip(poly, np.roll(poly, -1, axis=0)):
            n = max(int(np.linalg.norm(b - a) / step_m), 1)
            xy = a + (np.arange(n) + 0.5)[:, None] / n * (b - a)
            z = np.arange(0.15, min(top, 1.2), 0.05)
            out.append(np.column_stack([np.repeat(xy, len(z), axis=0), np.tile(z, len(xy))]))
    return np.vstack(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--room", default="0", help="a reconstruct_family room id: N (family_case) or hardK (default 0)")
    parser.add_argument("--keep", type=Path, default=Path("runs/benchmarks/fusion_open3d"),
                        help="reconstruct_family --keep folder: its roomID/twin_after is used, made first if missing")
    parser.add_argument("--open3d-python", default=os.environ.get("OPEN3D_PYTHON"), help="an interpreter that imports open3d")
    args = parser.parse_args(argv)
    if not args.open3d_python:
        parser.error("give --open3d-python (or set OPEN3D_PYTHON): an interpreter with `pip install open3d-cpu`")
    probe = subprocess.run([args.open3d_python, "-c", "import open3d"], capture_output=True, text=True)
    if probe.returncode != 0:
        parser.error(f"{args.open3d_python} cannot import open3d: {probe.stderr.strip().splitlines()[-1] if probe.stderr.strip() else 'no output'}")

    from scipy.spatial import cKDTree

    from benchmarks.reconstruct_family import evaluate_room, room_case
    from reconstruct import dense, fusion
    from reconstruct.config import FusionConfig
    from reconstruct.geometry import similarity_from_points
    from reconstruct.synthetic import render_case
    from teacher_drake.world.scene_geometry import footprint_polygon

    folder = args.keep / f"room{args.room}"
    twin = folder / "twin_after"
    if not (twin / "reconstruction_report.json").is_file():
        print(f"fusion_open3d: reconstructing room {args.room} into {twin} first", file=sys.stderr, flush=True)
        evaluate_room(args.room, args.keep, ["after"], num_threads=2)
    room, walk = room_case(args.room)
    video = render_case(folder, room, walk, reuse=True)
    report = json.loads((twin / "reconstruction_report.json").read_text())
    frames = dense.load(twin / "work" / "dense" / dense.DEPTH_NPZ)
    cams = report["cameras"]
    s, R, t = similarity_from_points(np.array([c["center"] for c in cams]), video.X_WC[[c["frame_index"] for c in cams], :3, 3])
    to_truth = lambda p: s * p @ R.T + t  # noqa: E731
    obstacles = [(np.asarray(footprint_polygon(ob), float), float(ob.height)) for ob in video.scene.obstacles if ob.name in video.objects]
    boundary = np.asarray(video.scene.boundary, float)

    conf = FusionConfig()
    seen = np.vstack([frames.points(i, stride=4)[0][:, :2] for i in range(len(frames.names))])
    grid = fusion.grid_around(np.percentile(seen, 0.1, axis=0) - 0.1, np.percentile(seen, 99.9, axis=0) + 0.1, conf)
    fusion.fuse(frames, grid, conf)  # the numba kernel's compilation, not timed
    start = time.perf_counter()
    fused = fusion.fuse(frames, grid, conf)
    ours_s = time.perf_counter() - start
    ours = fused.surface_points(far=True)[0]
    free_ijk = np.argwhere(fused.state == fusion.FREE)
    free_xyz = np.array([grid.x0, grid.y0, grid.z0]) + (free_ijk + 0.5) * grid.voxel

    with tempfile.TemporaryDirectory() as tmp:
        inp, out = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(inp, depth=frames.depth, K=frames.K, cam_from_world=frames.cam_from_world, voxel_m=conf.voxel_m,
                 sdf_trunc_m=3 * conf.voxel_m, max_depth_m=float(frames.depth.max()) + 0.1, weight_threshold=3.0)
        subprocess.run([args.open3d_python, str(Path(__file__).with_name("open3d_tsdf.py")), str(inp), str(out)], check=True)
        o3d = np.load(out)
        theirs, voxels, o3d_s, version = o3d["surface"], o3d["voxels"], float(o3d["seconds"]), str(o3d["version"])

    samples = true_samples(obstacles, boundary)
    result = {"room": args.room, "frames": len(frames.names), "depth_px": list(frames.depth.shape[1:]), "voxel_m": conf.voxel_m, "open3d_version": version}
    for name, pts in (("ours", ours), ("open3d", theirs)):
        p = to_truth(pts)
        band = (p[:, 2] > BAND_M[0]) & (p[:, 2] < BAND_M[1])
        d = true_surface_distance(p[band], obstacles, boundary)
        covered = cKDTree(p).query(samples, k=1)[0] <= COMPLETE_M
        result[name] = {"surface_points": int(len(pts)), "accuracy_median_m": round(float(np.median(d)), 4),
                        "accuracy_p90_m": round(float(np.percentile(d, 90)), 4), "completeness": round(float(covered.mean()), 3)}
    result["ours"]["seconds"] = round(ours_s, 2)
    result["open3d"]["seconds"] = round(o3d_s, 2)
    held = cKDTree(voxels).query(free_xyz, k=1, distance_upper_bound=0.5 * conf.voxel_m)[0] < np.inf if len(voxels) else np.zeros(len(free_xyz), bool)
    result["ours"]["free_voxels"] = int(len(free_xyz))
    result["open3d"]["voxels_held"] = int(len(voxels))
    result["open3d"]["share_of_our_free_voxels_held"] = round(float(held.mean()), 3)
    print(json.dumps(result, indent=1))
    o, r = result["ours"], result["open3d"]
    print(f"fusion_open3d room {args.room}: accuracy median {100 * o['accuracy_median_m']:.1f} cm (Open3D TSDF {100 * r['accuracy_median_m']:.1f} cm), "
          f"completeness {100 * o['completeness']:.0f} % ({100 * r['completeness']:.0f} %), {o['seconds']:.1f} s ({r['seconds']:.1f} s); "
          f"Open3D holds {100 * r['share_of_our_free_voxels_held']:.0f} % of the voxels we know to be free")
    return 0


if __name__ == "__main__":
    sys.exit(main())

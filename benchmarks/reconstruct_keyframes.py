"""Frames and SfM only, per frame-selection config, on family rooms (reconstruct.synthetic.family_case): today's even
spread by stride (the baseline) against keyframes chosen by motion (reconstruct.frames.motion_keyframes), with and
without the long-range pairs checked against the chained rotations (reconstruct.pairs), in one run.

Configs (48 kept frames at most, as benchmarks/reconstruct_family.py keeps):

- ``stride``: the default FramesConfig and SfmConfig (the baseline);
- ``motion``: ``frames.mode = 'motion'``, SfM as ``stride``;
- ``motion_poses``: ``motion`` with the pairs' relative poses computed (COLMAP's ``compute_relative_pose``) but none
  deleted (``chain_max_deg = 180``), so the pair diagnostics below see every pair;
- ``motion_chain``: ``motion`` with ``sfm.chain_max_deg`` = ``--chain-deg``.

Per room and config: kept and registered frames, median and largest camera-centre error after the similarity that
maps the registered centres onto the true ones (m), whether the model is right (95 % registered, median error
5 cm: benchmarks/reconstruct_family.py's targets), the frames and SfM time (s). For ``motion_poses``, per verified
long-range pair: its disagreement with the chain (deg), its rotation error against the truth (deg; COLMAP's
relative poses come from the fundamental matrix and its initial focal guess, 1.2 x the longest side, so they are
off even for right matches) and the share of its inlier matches on the true epipolar geometry (Sampson distance
under 2 px with the true poses and focal): a pair under 80 % is wrong (the measure of docs/reconstruct.md's
fold analysis), and the chain angles of the wrong and the right pairs say what a threshold would delete.

    python benchmarks/reconstruct_keyframes.py --seeds 0 2 6 1 3 --keep /tmp/kf
    python benchmarks/reconstruct_keyframes.py --seeds --phone 2 3 --duration 20 --kept 96 --configs stride motion

``--phone N`` films family room N as a phone does instead (reconstruct.synthetic.phone_case: 30 fps, the walk in
real time, ``--duration`` s), named ``pN``.

Prints one JSON line per room and config, then a markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

KEPT_FRAMES = 48
CONFIGS = ("stride", "motion", "motion_poses", "motion_chain")


def configs(chain_deg: float, num_threads: int, kept: int = KEPT_FRAMES) -> dict:
    """(FramesConfig, SfmConfig) by config name, ``kept`` frames at most."""
    from reconstruct.config import FramesConfig, SfmConfig

    sfm = SfmConfig(num_threads=num_threads)
    stride = FramesConfig(num_frames=kept)
    motion = replace(stride, mode="motion")
    return {"stride": (stride, sfm), "motion": (motion, sfm), "motion_poses": (motion, replace(sfm, chain_max_deg=180.0)),
            "motion_chain": (motion, replace(sfm, chain_max_deg=chain_deg))}


def camera_errors(sparse_dir: Path, X_WC) -> tuple[list[int], "np.ndarray"]:
    """Decoded frame indices of the registered images and their camera-centre errors (m) after the least-squares
    similarity onto the true centres X_WC[:, :3, 3]."""
    import numpy as np
    import pycolmap

    from reconstruct.frames import frame_index
    from reconstruct.geometry import similarity_from_points

    model = pycolmap.Reconstruction(str(sparse_dir))
    images = sorted(model.images.values(), key=lambda im: im.name)
    idx = [frame_index(im.name) for im in images]
    est = np.array([im.projection_center() for im in images])
    true = np.asarray(X_WC)[idx, :3, 3]
    s, R, t = similarity_from_points(est, true)
    return idx, np.linalg.norm(s * est @ R.T + t - true, axis=1)


def true_inlier_share(keypoints_i, keypoints_j, matches, X_WC_i, X_WC_j, focal_px: float, size=(640, 480), max_px: float = 2.0) -> float:
    """Share of ``matches`` (M, 2: keypoint rows of frame i, of frame j) within ``max_px`` (Sampson distance, px) of
    the true epipolar geometry of frames i and j (true poses X_WC, m; focal, px; principal point at the centre)."""
    import numpy as np

    K = np.array([[focal_px, 0, size[0] / 2], [0, focal_px, size[1] / 2], [0, 0, 1.0]])
    X_ji = np.linalg.inv(X_WC_j) @ X_WC_i
    t = X_ji[:3, 3]
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ X_ji[:3, :3]
    F = np.linalg.inv(K).T @ E @ np.linalg.inv(K)
    a = np.column_stack([keypoints_i[matches[:, 0], :2], np.ones(len(matches))])
    b = np.column_stack([keypoints_j[matches[:, 1], :2], np.ones(len(matches))])
    Fa, Ftb = a @ F.T, b @ F
    sampson = np.einsum("ij,ij->i", b, Fa) ** 2 / (Fa[:, 0] ** 2 + Fa[:, 1] ** 2 + Ftb[:, 0] ** 2 + Ftb[:, 1] ** 2)
    return float(np.mean(np.sqrt(sampson) < max_px))


def pair_diagnostics(database: Path, names: list[str], X_WC, focal_px: float) -> list[dict]:
    """Per verified long-range pair of ``database`` (30+ inliers): chain disagreement (deg), its relative rotation's
    error against the true cam_j_from_cam_i (deg) and its inliers' share on the true epipolar geometry."""
    import numpy as np
    import pycolmap

    from reconstruct.frames import frame_index
    from reconstruct.pairs import chain_disagreement, rotation_angle_deg
    from reconstruct.sfm import MIN_PAIR_INLIERS

    X_WC = np.asarray(X_WC)
    rotations, shares = {}, {}
    with pycolmap.Database.open(str(database)) as db:
        position = {img.image_id: names.index(img.name) for img in db.read_all_images()}
        for pair_id, g in zip(*db.read_two_view_geometries()):
            if len(g.inlier_matches) < MIN_PAIR_INLIERS:
                continue
            id1, id2 = pycolmap.pair_id_to_image_pair(pair_id)
            a, b = position[id1], position[id2]
            matches = np.asarray(g.inlier_matches)
            R = np.asarray(g.cam2_from_cam1.rotation.matrix())
            if a > b:
                R, a, b, id1, id2, matches = R.T, b, a, id2, id1, matches[:, ::-1]
            rotations[(a, b)] = R
            shares[(a, b)] = true_inlier_share(db.read_keypoints(id1), db.read_keypoints(id2), matches, X_WC[frame_index(names[a])],
                                               X_WC[frame_index(names[b])], focal_px)
    rows = []
    for (i, j), angle in chain_disagreement(rotations).items():
        X_ji = np.linalg.inv(X_WC[frame_index(names[j])]) @ X_WC[frame_index(names[i])]
        rows.append({"pair": [i, j], "chain_deg": round(angle, 2), "rotation_error_deg": round(rotation_angle_deg(rotations[(i, j)].T @ X_ji[:3, :3]), 2),
                     "true_inlier_share": round(shares[(i, j)], 3)})
    return rows


def evaluate_room(room_id: str, root: Path, names: list[str], chain_deg: float, num_threads: int, kept_frames: int, duration_s: float) -> list[dict]:
    """Room ``room_id`` ('N': family_case(N); 'pN': phone_case(N, duration_s)) rendered (cached under ``root``) and
    put through frames and SfM with each named config; one row per config."""
    import numpy as np

    from reconstruct import frames, sfm
    from reconstruct.errors import ReconstructionError
    from reconstruct.synthetic import family_case, phone_case, render_case, render_phone

    folder = root / f"room{room_id}"
    if room_id.startswith("p"):
        room, walk, phone = phone_case(int(room_id[1:]), duration_s)
        video = render_phone(folder, room, walk, phone, reuse=True)
    else:
        room, walk = family_case(int(room_id))
        video = render_case(folder, room, walk, reuse=True)
    rows = []
    for name in names:
        frames_conf, sfm_conf = configs(chain_deg, num_threads, kept_frames)[name]
        work = folder / f"kf_{name}_{kept_frames}"
        row = {"room": room_id, "config": name, "pattern": walk.pattern, "repeats": room.wall_tile_m > 0, "frames_rendered": len(video.X_WC)}
        start = time.perf_counter()
        frames_json = frames.main(frames_conf, video.video, work / "frames")
        row["frames_s"] = round(time.perf_counter() - start, 1)
        info = json.loads(frames_json.read_text())
        kept = [f["name"] for f in info["frames"]]
        row["kept"] = len(kept)
        row["selection"] = info.get("selection")
        start = time.perf_counter()
        try:
            summary = json.loads(sfm.main(sfm_conf, frames_json, work / "sfm").read_text())
        except ReconstructionError as err:
            row.update(error=str(err).splitlines()[0], right=False, sfm_s=round(time.perf_counter() - start, 1))
            rows.append(row)
            continue
        row["sfm_s"] = round(sum(summary["timings"].values()), 1)
        idx, errors = camera_errors(work / "sfm" / "sparse", video.X_WC)
        row.update(registered=len(idx), registered_fraction=round(len(idx) / len(kept), 3), center_error_median_m=round(float(np.median(errors)), 4),
                   center_error_max_m=round(float(errors.max()), 4))
        row["right"] = row["registered_fraction"] >= 0.95 and row["center_error_median_m"] <= 0.05
        if summary.get("pair_check"):
            row["pairs_checked"] = summary["pair_check"]["checked"]
            row["pairs_deleted"] = len(summary["pair_check"]["rejected"])
        if name == "motion_poses":
            diag = pair_diagnostics(work / "sfm" / "database.db", kept, video.X_WC, video.focal_px)
            wrong = [d for d in diag if d["true_inlier_share"] < 0.8]
            right = [d for d in diag if d["true_inlier_share"] >= 0.8]
            row["long_range_pairs"] = len(diag)
            row["wrong_pairs"] = len(wrong)
            row["wrong_chain_deg"] = sorted(d["chain_deg"] for d in wrong)
            row["right_chain_deg_quantiles"] = [round(float(q), 2) for q in np.percentile([d["chain_deg"] for d in right], [50, 90, 100])] if right else None
            row["right_rotation_error_deg_median"] = round(float(np.median([d["rotation_error_deg"] for d in right])), 2) if right else None
        rows.append(row)
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| room | walk, textures, frames rendered | config | kept | registered | median / max camera error | right | frames + SfM time |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        walk = f"{r['pattern']}, {'repeating' if r['repeats'] else 'non-repeating'}, {r['frames_rendered']}"
        if "error" in r:
            lines.append(f"| {r['room']} | {walk} | {r['config']} | {r['kept']} | {r['error']} | | no | {r['frames_s'] + r['sfm_s']:.0f} s |")
            continue
        lines.append(f"| {r['room']} | {walk} | {r['config']} | {r['kept']} | {r['registered']} ({100 * r['registered_fraction']:.0f} %) | "
                     f"{100 * r['center_error_median_m']:.1f} / {100 * r['center_error_max_m']:.1f} cm | {'yes' if r['right'] else 'no'} | "
                     f"{r['frames_s']:.0f} + {r['sfm_s']:.0f} s |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 2, 6, 1, 3], help="family rooms (default: 0, 2, 6 right today; 1, 3 fold)")
    parser.add_argument("--phone", type=int, nargs="*", default=[], help="family rooms filmed as a phone does (phone_case)")
    parser.add_argument("--duration", type=float, default=20.0, help="phone videos' length, s (default 20)")
    parser.add_argument("--kept", type=int, default=KEPT_FRAMES, help=f"frames kept at most (default {KEPT_FRAMES})")
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=CONFIGS)
    parser.add_argument("--chain-deg", type=float, default=10.0, help="motion_chain's sfm.chain_max_deg (default 10)")
    parser.add_argument("--threads", type=int, default=2, help="pycolmap threads (default 2)")
    parser.add_argument("--keep", type=Path, help="keep videos and stage outputs here (a rerun reuses them)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for room_id in [str(s) for s in args.seeds] + [f"p{s}" for s in args.phone]:
            for row in evaluate_room(room_id, args.keep or Path(tmp), args.configs, args.chain_deg, args.threads, args.kept, args.duration):
                print(json.dumps(row), flush=True)
                rows.append(row)
    print(json.dumps({"seconds": round(time.perf_counter() - start), **{c: sum(r["right"] for r in rows if r["config"] == c) for c in args.configs}}))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

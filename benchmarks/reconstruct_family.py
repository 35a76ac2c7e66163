"""``dcbf reconstruct`` over a seeded family of test rooms, next to pycolmap's default SfM options, in one run.

Rooms and walks come from reconstruct.synthetic.family_case (size, texture
contrast, 2-6 box / cylinder / prism obstacles, marker on the floor, on a wall or
none, phone height and tilt, walk pattern loop / S-walk / out and back / turn on
the spot, and 48, 72 or 96 rendered frames over the same walk, of which the
pipeline keeps 48). Each room is reconstructed twice with the whole pipeline
(same frames, same align / obstacles / export stages):

- ``ours``: the default ReconstructConfig;
- ``defaults`` (the baseline): SfM with pycolmap's own defaults (8192 SIFT
  features, first octave -1, ``match_sequential`` with its default overlap 10 and
  quadratic overlap, no extra pairs, ``incremental_mapping`` defaults).

Per room and config: registered fraction (of kept frames), median camera-centre
error after the similarity alignment to the truth, focal error, up-axis error,
scale error (when a marker gives the scale), the worst obstacle footprint IoU
(also over the obstacles seen within 3 m in 5+ frames: the others are only seen
from across the room, if at all) and each obstacle's IoU, the missed-obstacle
gate's share of unexplained above-floor points,
whether the quality gates refused the twin (and which check), and whether the
issue-15 targets hold (95 % registered, 5 cm, 2 deg, 3 % with a marker, IoU 0.5;
a refused twin counts as handled when it misses them). A refused twin is then
rebuilt with ``accept_low_quality`` so its numbers still appear.

    python benchmarks/reconstruct_family.py                 # rooms 0-7
    python benchmarks/reconstruct_family.py --seeds 0 3 --configs ours
    python benchmarks/reconstruct_family.py --keep /tmp/family   # keep videos and twins (reruns reuse them)

Prints one JSON line per room and config as it goes, then the JSON summary and a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path and its own name
# would shadow the ``reconstruct`` package: drop that entry.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

KEPT_FRAMES = 48
OBSTACLE_CHECKS = ("unexplained_obstacle_points",)
"""Quality checks on the obstacle stage, not the SfM model (model_handled ignores them)."""
TARGETS = {"registered_fraction": 0.95, "center_error_median_m": 0.05, "up_error_deg": 2.0, "scale_error": 0.03, "min_iou": 0.5}


def configs(num_threads: int) -> dict:
    """The two SfM settings compared, by name, as whole-pipeline configs (48 kept frames)."""
    from reconstruct.config import FramesConfig, ReconstructConfig, SfmConfig

    ours = ReconstructConfig(frames=FramesConfig(num_frames=KEPT_FRAMES))
    ours = replace(ours, sfm=replace(ours.sfm, num_threads=num_threads))
    pycolmap_defaults = SfmConfig(max_num_features=8192, first_octave=-1, overlap=10, quadratic_overlap=True, num_threads=num_threads)
    return {"ours": ours, "defaults": replace(ours, sfm=pycolmap_defaults)}


def seen_close(X_WC, footprint, focal_px: float, max_distance_m: float = 3.0, min_frames: int = 5) -> bool:
    """Whether an obstacle's footprint centre (at 0.3 m height) is in the image and within ``max_distance_m`` in at least
    ``min_frames`` frames (640 x 480): an obstacle seen only from afar or never in view cannot get a good footprint."""
    import numpy as np

    centre = np.append(np.mean(footprint, axis=0), 0.3)
    frames = 0
    for X in X_WC:
        p_C = X[:3, :3].T @ (centre - X[:3, 3])
        if 0.3 < p_C[2] and np.linalg.norm(p_C) < max_distance_m:
            u, v = focal_px * p_C[:2] / p_C[2]
            frames += abs(u) < 320 and abs(v) < 240
    return frames >= min_frames


def evaluate_room(seed: int, root: Path, names: list[str], num_threads: int) -> list[dict]:
    """Render room ``seed`` (cached under ``root``) and reconstruct it with each named config; one row per config."""
    from reconstruct.errors import LowQualityError, ReconstructionError
    from reconstruct.evaluate import compare
    from reconstruct.pipeline import run
    from reconstruct.synthetic import family_case, render_case
    from teacher_drake.world.scene_geometry import footprint_polygon

    room, walk = family_case(seed)
    folder = root / f"room{seed}"
    video = render_case(folder, room, walk, reuse=True)
    truth = {ob.name: footprint_polygon(ob) for ob in video.scene.obstacles if ob.name in video.objects}
    rows = []
    for name in names:
        conf = configs(num_threads)[name]
        conf = replace(conf, scale=replace(conf.scale, aruco_size_m=video.marker_size_m))
        twin = folder / f"twin_{name}"
        start = time.perf_counter()
        refused, error = None, None
        try:
            report_path = run(conf, video.video, twin, quiet=True)
        except LowQualityError as err:
            refused = str(err)
            report_path = run(replace(conf, quality=replace(conf.quality, accept_low_quality=True)), video.video, twin, quiet=True)
        except ReconstructionError as err:
            error, report_path = str(err), None
        seconds = time.perf_counter() - start
        row = {"room": seed, "config": name, "pattern": video.meta["pattern"], "marker": video.meta["marker"], "frames_rendered": walk.num_frames,
               "objects": len(video.objects), "seconds": round(seconds, 1)}
        if report_path is None:
            row.update(failed=error.splitlines()[0], refused=True, meets_targets=False, handled=True, model_handled=True)
            rows.append(row)
            continue
        report = json.loads(report_path.read_text())
        # SfM's own time, from its summary: still right when a rerun with --keep skips the stage.
        row["sfm_s"] = round(sum(json.loads((twin / "work" / "sfm" / "sfm.json").read_text())["timings"].values()), 1)
        acc = compare(report, video.X_WC, truth)
        f = float(report["sfm"]["camera"]["params"][0])
        row.update(
            registered_fraction=round(acc["registered_fraction"], 3),
            center_error_median_m=round(acc["center_error_median_m"], 4),
            center_error_max_m=round(acc["center_error_max_m"], 4),
            focal_error=round(abs(f / video.focal_px - 1.0), 4),
            up_error_deg=round(acc["floor_normal_error_deg"], 2),
            scale_source=report["scale"]["source"],
            scale_error=round(acc["scale_error"], 4),
            min_iou=round(min(acc["obstacle_iou"].values()), 3) if acc["obstacle_iou"] else None,
            min_iou_seen_close=_min_or_none([iou for ob, iou in acc["obstacle_iou"].items() if seen_close(video.X_WC, truth[ob], video.focal_px)]),
            obstacle_iou={ob: round(iou, 2) for ob, iou in acc["obstacle_iou"].items()},
            unexplained_obstacle_points=next((round(c["value"], 3) for c in report["quality"]["checks"] if c["name"] == "unexplained_obstacle_points"), None),
            marker_pnp_spread=(report.get("marker") or {}).get("pnp_spread"),
            refused=refused is not None,
            failed_checks=[c["name"] for c in report["quality"]["checks"] if not c["passed"]],
        )
        misses = [k for k, bar in TARGETS.items()
                  if row.get(k) is not None and not (k == "scale_error" and report["scale"]["source"] != "aruco")
                  and (row[k] < bar if k in ("registered_fraction", "min_iou") else row[k] > bar)]
        row["misses"] = misses
        row["meets_targets"] = not misses and not row["refused"]
        # A room is handled when its twin meets the targets, or misses them and is refused with a reason;
        # model_handled asks the same of the SfM-side targets only (all but the footprint IoU), and of the model's own gates.
        row["handled"] = row["meets_targets"] or (bool(misses) and row["refused"])
        model_misses = [k for k in misses if k != "min_iou"]
        model_refused = any(c not in OBSTACLE_CHECKS for c in row["failed_checks"]) if row["refused"] else False
        row["model_handled"] = (not model_misses and not model_refused) or (bool(model_misses) and row["refused"])
        rows.append(row)
    return rows


def _min_or_none(values: list[float]) -> float | None:
    return round(min(values), 3) if values else None


def table(rows: list[dict]) -> str:
    """The per-room rows as a markdown table (ours next to the defaults)."""

    def cell(r: dict) -> str:
        if "registered_fraction" not in r:
            return f"exit 1: {r['failed']}"
        scale = f"{100 * r['scale_error']:.1f} %" if r["scale_source"] == "aruco" else "-"
        iou = "-" if r["min_iou"] is None else f"{r['min_iou']:.2f}"
        if r.get("min_iou_seen_close") is not None:
            iou += f" ({r['min_iou_seen_close']:.2f})"
        verdict = "refused: " + ", ".join(r["failed_checks"]) if r["refused"] else ("ok" if r["meets_targets"] else "accepted, misses " + ", ".join(r["misses"]))
        return (f"{100 * r['registered_fraction']:.0f} % / {100 * r['center_error_median_m']:.1f} cm / {100 * r['focal_error']:.1f} % / "
                f"{r['up_error_deg']:.1f} deg / {scale} / {iou} / {r['sfm_s']:.0f} s / {verdict}")

    lines = ["| room | walk, marker, frames | config | registered / median error / focal / up / scale / min IoU (of those seen within 3 m) / SfM time / verdict |",
             "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['room']} | {r['pattern']}, {r['marker']}, {r['frames_rendered']} | {r['config']} | {cell(r)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(8)), help="family rooms (default 0-7)")
    parser.add_argument("--configs", nargs="+", default=["ours", "defaults"], choices=["ours", "defaults"])
    parser.add_argument("--threads", type=int, default=2, help="pycolmap threads (default 2)")
    parser.add_argument("--keep", type=Path, help="keep videos and twins here (a rerun reuses them) instead of a temporary folder")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        for seed in args.seeds:
            for row in evaluate_room(seed, root, args.configs, args.threads):
                print(json.dumps(row), flush=True)
                rows.append(row)
    summary = {"cores": len(os.sched_getaffinity(0)), "threads": args.threads, "seconds": round(time.perf_counter() - start), "targets": TARGETS}
    for name in args.configs:
        mine = [r for r in rows if r["config"] == name]
        summary[name] = {
            "rooms": len(mine),
            "meet_targets": sum(r["meets_targets"] for r in mine),
            "refused": sum(r["refused"] for r in mine),
            "handled": sum(r["handled"] for r in mine),
            "wrong_but_accepted": sum(not r["handled"] for r in mine),
            "model_right_or_refused": sum(r["model_handled"] for r in mine),
            "sfm_s": round(sum(r.get("sfm_s", 0.0) for r in mine)),
        }
    print(json.dumps(summary, indent=1))
    print(table(rows))
    print(" | ".join(
        f"{name}: {s['meet_targets']}/{s['rooms']} rooms meet the targets, {s['refused']} refused, {s['wrong_but_accepted']} wrong but accepted "
        f"({s['model_right_or_refused']}/{s['rooms']} with the model right or refused), SfM {s['sfm_s']} s"
        for name, s in ((n, summary[n]) for n in args.configs)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

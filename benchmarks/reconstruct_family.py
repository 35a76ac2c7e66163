"""``dcbf reconstruct`` over a seeded family of test rooms: footprints from dense depth (after issue 26) next to the
landed sparse footprints (before), and optionally next to pycolmap's default SfM options, in one run.

Rooms and walks come from reconstruct.synthetic.family_case (size, texture
contrast, 2-6 box / cylinder / prism obstacles, marker on the floor, on a wall or
none, phone height and tilt, walk pattern loop / S-walk / out and back / turn on
the spot, and 48, 72 or 96 rendered frames over the same walk, of which the
pipeline keeps 48), plus the hard rooms of issue 26 (reconstruct.synthetic.hard_case,
named ``hard0``-``hard4``: tall and thin obstacles, obstacles near walls, a walk that
never goes behind anything, the issue's own room at 240 frames, 120 kept, and a walk round each
of three obstacles at 120 frames, all kept). Each room is
reconstructed with the whole pipeline per config:

- ``after``: the default ReconstructConfig (walls and footprints from dense depth fused
  into an occupied / free / unknown voxel grid, the observed-share gates);
- ``before`` (the baseline, the landed code path): ``obstacles.source = 'sparse'``, walls and
  footprints from the SfM points (no dense stage, no observed-share gates). It shares the
  frames, SfM and align stages with ``after`` (the same config makes the same model);
- ``defaults``: ``after`` with SfM at pycolmap's own defaults (8192 SIFT features, first
  octave -1, ``match_sequential`` with its default overlap 10 and quadratic overlap).

Per obstacle: footprint IoU, relative height error, frames (of those kept) that have it in
view within 6 m, and for ``after`` its observed perimeter share and whether its back was
inferred; per room: footprints vs true obstacles, walls found (a reconstructed wall within
0.2 m and 10 deg of a true wall's inner face), and the issue-26 targets: every obstacle taller
than 0.4 m seen in 10+ frames at IoU >= 0.5, their mean IoU >= 0.75, heights within 10 %,
every wall found, and no twin accepted with such an obstacle below IoU 0.4.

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

    python benchmarks/reconstruct_family.py                 # rooms 0-7 and hard0-hard4, before and after
    python benchmarks/reconstruct_family.py --seeds 0 3 --hard --configs after
    python benchmarks/reconstruct_family.py --keep /tmp/family   # keep videos and twins (reruns reuse them)
    python benchmarks/reconstruct_family.py --phone --keep /tmp/phone              # the 12 phone rooms, pre40 and today
    python benchmarks/reconstruct_family.py --phone 2 3 --duration 20 --kept 96 --keep /tmp/phone

``--phone [N ...]`` films family rooms N (default PHONE_ROOMS: 12 rooms, 6 with repeating textures, 4 turning on the
spot) as a phone does (reconstruct.synthetic.phone_case: 30 fps, the walk in real time, blur, exposure steps, a
breathing focal length, ``--duration`` s), rooms named ``pN``, and compares, in one run, ``pre40`` (the SfM defaults
before 2026-12-25, PRE40_SFM and PRE40_DENSE: COLMAP's focal guess, no loop check, one focal for all frames, a depth
map for every frame: the baseline) with
``today`` (the default ReconstructConfig, whose SfM has issue 40's settings since then: the focal from the view graph,
the long-range pairs checked against a model of the window pairs, a focal length per frame after mapping; ``issue40``
names those settings over the defaults explicitly, the same config today). Both keep ``--kept`` frames (default 4 a
second of video). With
``--keep``, each room's rows are stored beside its twins (``rows_CONFIG.json``, with the config they came from) and a
rerun with the same config reuses them, so a run cut short resumes at the next room. The one-line summary counts the
issue's right models: 95 % registered and a median camera error of 2 cm or less.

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
OBSTACLE_CHECKS = ("unexplained_obstacle_points", "observed_boundary_share", "observed_obstacle_surface", "obstacle_inferred_area", "obstacle_frames_in_view",
                  "obstacle_tops_unseen")
"""Quality checks on the obstacle stage, not the SfM model (model_handled ignores them)."""
TARGETS = {"registered_fraction": 0.95, "center_error_median_m": 0.05, "up_error_deg": 2.0, "scale_error": 0.03, "min_iou": 0.5}
OBSTACLE_TARGETS = {"min_iou": 0.5, "mean_iou": 0.75, "height_error": 0.10, "accepted_min_iou": 0.4, "min_height_m": 0.4, "min_frames": 10}
"""Issue 26, over the obstacles taller than min_height_m in view in min_frames+ kept frames."""
CONFIGS = ("after", "before", "defaults", "today", "issue40", "pre40")
PHONE_ROOMS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 11, 13, 15)
"""Family rooms filmed as a phone does by --phone: repeating textures in 1, 3, 4, 5, 6 and 15; turns on the spot in
3, 7, 11 and 15 (and every walk but a loop turns 180 deg on the spot at the end of each pass)."""
PHONE_SFM = dict(calibrate_focal=True, loop_check_px=4.0, refine_focal_per_frame=True)
"""issue40's SfM settings (reconstruct.config.SfmConfig), the defaults since 2026-12-25."""
PRE40_SFM = dict(calibrate_focal=False, loop_check_px=0.0, refine_focal_per_frame=False)
"""The SfM defaults before 2026-12-25 (``pre40``: the baseline of --phone; with PRE40_DENSE)."""
PRE40_DENSE = dict(max_frames=0)
"""The dense stage's defaults before 2026-12-25: a depth map for every registered frame."""
PHONE_TARGETS = {"registered_fraction": 0.95, "center_error_median_m": 0.02}
"""Issue 40's right model."""


def configs(num_threads: int) -> dict:
    """The settings compared, by name, as whole-pipeline configs (48 kept frames)."""
    from reconstruct.config import FramesConfig, ReconstructConfig, SfmConfig

    after = ReconstructConfig(frames=FramesConfig(num_frames=KEPT_FRAMES))
    after = replace(after, sfm=replace(after.sfm, num_threads=num_threads))
    before = replace(after, obstacles=replace(after.obstacles, source="sparse"))
    pycolmap_defaults = SfmConfig(max_num_features=8192, first_octave=-1, overlap=10, quadratic_overlap=True, num_threads=num_threads)
    return {"after": after, "before": before, "defaults": replace(after, sfm=pycolmap_defaults), "today": after,
            "issue40": replace(after, sfm=replace(after.sfm, **PHONE_SFM)), "pre40": replace(after, sfm=replace(after.sfm, **PRE40_SFM), dense=replace(after.dense, **PRE40_DENSE))}


def frames_in_view(X_WC, footprint, height: float, focal_px: float, max_distance_m: float = 6.0) -> int:
    """Frames (640 x 480, principal point at the centre) that have an obstacle's footprint centre at half its height in
    the image within ``max_distance_m``: the twin's own gate rule (``reconstruct.obstacles.measures.frames_in_view``) on the true
    obstacle and the true cameras X_WC (N, 4, 4)."""
    import numpy as np

    from reconstruct.obstacles.measures import frames_in_view as in_view

    X_WC = np.asarray(X_WC, float)
    R_CW = np.transpose(X_WC[:, :3, :3], (0, 2, 1))
    cam_from_world = np.concatenate([R_CW, -np.einsum("nij,nj->ni", R_CW, X_WC[:, :3, 3])[:, :, None]], axis=2)
    K = np.array([[focal_px, 0.0, 319.5], [0.0, focal_px, 239.5], [0.0, 0.0, 1.0]])
    return in_view(cam_from_world, K, (640, 480), footprint, height, max_distance_m)


def walls_found(report: dict, boundary, similarity) -> int:
    """True walls (the sides of the scene boundary, CCW) matched by a reconstructed wall within 0.2 m and 10 deg."""
    import numpy as np

    s, R, t = similarity
    boundary = np.asarray(boundary, float)
    found = 0
    for a, b in zip(boundary, np.roll(boundary, -1, axis=0)):
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        for wall in report["walls"]:
            ends = np.array([wall["p1"] + [0.0], wall["p2"] + [0.0]])
            e = (s * ends @ R.T + t)[:, :2]
            w = (e[1] - e[0]) / max(np.linalg.norm(e[1] - e[0]), 1e-9)
            if abs(w @ d) > np.cos(np.radians(10)) and np.all(np.abs((e - a) @ n) < 0.2):
                found += 1
                break
    return found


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


def kept_frames(room_id: str, phone_kept: int = 0) -> int:
    """Frames the pipeline keeps: KEPT_FRAMES, but 120 (of 240) in the issue's room (hard3), as in the issue, and all
    120 in the circling room (hard4: at 48, its turns round the obstacles would move 24 deg from one frame to the next);
    ``phone_kept`` in a phone room ('pN')."""
    if room_id.startswith("p"):
        return phone_kept
    return 120 if room_id in ("hard3", "hard4") else KEPT_FRAMES


def room_case(room_id: str):
    """(RoomSpec, WalkSpec) of a benchmark room: 'N' is family_case(N), 'hardK' is hard_case(K)."""
    from reconstruct.synthetic import family_case, hard_case

    return hard_case(int(room_id[4:])) if room_id.startswith("hard") else family_case(int(room_id))


def evaluate_room(room_id: str, root: Path, names: list[str], num_threads: int, phone_duration_s: float = 60.0, phone_kept: int = 0,
                  cache_rows: bool = False) -> list[dict]:
    """Render room ``room_id`` (cached under ``root``; 'pN': family room N filmed by a phone for ``phone_duration_s``,
    ``phone_kept`` frames kept) and reconstruct it with each named config; one row per config. With ``cache_rows``, a
    config's row is stored in the room's folder and reused when the same config asks again."""
    import shutil

    from reconstruct.synthetic import phone_case, render_case, render_phone

    folder = root / f"room{room_id}"
    if room_id.startswith("p"):
        room, walk, phone = phone_case(int(room_id[1:]), phone_duration_s)
        video = render_phone(folder, room, walk, phone, reuse=True)
    else:
        room, walk = room_case(room_id)
        video = render_case(folder, room, walk, reuse=True)
    rows = []
    for name in names:
        conf = configs(num_threads)[name]
        conf = replace(conf, scale=replace(conf.scale, aruco_size_m=video.marker_size_m), frames=replace(conf.frames, num_frames=kept_frames(room_id, phone_kept)))
        cached = folder / f"rows_{name}.json"
        if cache_rows and cached.is_file() and json.loads(cached.read_text())["config"] == repr(conf):
            rows.append(json.loads(cached.read_text())["row"])
            continue
        twin = folder / f"twin_{name}"
        shared = {"before": (("after",), ("frames", "sfm", "align")), "after": (("before",), ("frames", "sfm", "align")),
                  "today": (("issue40", "pre40"), ("frames",)), "issue40": (("today", "pre40"), ("frames",)), "pre40": (("today", "issue40"), ("frames",))}
        if name in shared:
            # before and after share the frames, SfM and align stages, today, issue40 and pre40 the frames (same configs): made once, copied.
            for other in (folder / f"twin_{o}" for o in shared[name][0]):
                for stage in shared[name][1]:
                    if (other / "work" / stage).is_dir() and not (twin / "work" / stage).is_dir():
                        shutil.copytree(other / "work" / stage, twin / "work" / stage)
        row = _evaluate_config(room_id, name, conf, video, twin)
        if cache_rows:
            cached.write_text(json.dumps({"config": repr(conf), "row": row}))
        rows.append(row)
    return rows


def _evaluate_config(room_id: str, name: str, conf, video, twin: Path) -> dict:
    """One room reconstructed with one config into ``twin``: the benchmark's row (see the module docstring)."""
    import numpy as np

    from reconstruct.errors import LowQualityError, ReconstructionError
    from reconstruct.evaluate import compare
    from reconstruct.geometry import similarity_from_points
    from reconstruct.pipeline import run
    from teacher_drake.world.scene_geometry import footprint_polygon

    truth = {ob.name: footprint_polygon(ob) for ob in video.scene.obstacles if ob.name in video.objects}
    heights = {ob.name: ob.height for ob in video.scene.obstacles if ob.name in video.objects}
    start, cpu = time.perf_counter(), time.process_time()
    refused, error = None, None
    try:
        try:
            report_path = run(conf, video.video, twin, quiet=True)
        except LowQualityError as err:
            refused = str(err)
            report_path = run(replace(conf, quality=replace(conf.quality, accept_low_quality=True)), video.video, twin, quiet=True)
    except ReconstructionError as err:
        error, report_path = str(err), None
    except Exception as err:  # a crash is a result too (the landed code path crashes on some broken models)
        error, report_path = f"crashed: {type(err).__name__}: {err}", None
    seconds = time.perf_counter() - start
    row = {"room": room_id, "config": name, "pattern": video.meta["pattern"], "marker": video.meta["marker"], "frames_rendered": len(video.X_WC),
           "objects": len(video.objects), "seconds": round(seconds, 1), "cpu_s": round(time.process_time() - cpu, 1)}
    if report_path is None:
        row.update(failed=error.splitlines()[0], refused=True, meets_targets=False, handled=True, model_handled=True, obstacles_ok=False, obstacles_handled=True)
        return row
    report = json.loads(report_path.read_text())
    # SfM's own time, from its summary: still right when a rerun with --keep skips the stage.
    row["sfm_s"] = round(sum(json.loads((twin / "work" / "sfm" / "sfm.json").read_text())["timings"].values()), 1)
    dense_json = twin / "work" / "dense" / "dense.json"
    row["dense_s"] = round(sum(json.loads(dense_json.read_text())["timings_s"].values()), 1) if name != "before" and dense_json.is_file() else None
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
    # Issue 26: per obstacle, the best-overlapping footprint's height and observed share.
    cams = report["cameras"]
    est = np.array([c["center"] for c in cams])
    kept_X = video.X_WC[[c["frame_index"] for c in cams]]
    sim = similarity_from_points(est, kept_X[:, :3, 3])
    objects = [ob for ob in report["obstacles"] if ob["kind"] == "object"]
    per = {}
    for ob_name, poly in truth.items():
        best, match = 0.0, None
        for ob in objects:
            fp = np.asarray(ob["footprint"], float)
            moved = (sim[0] * np.column_stack([fp, np.zeros(len(fp))]) @ sim[1].T + sim[2])[:, :2]
            from reconstruct.evaluate import polygon_iou

            iou = polygon_iou(moved, poly)
            if iou > best:
                best, match = iou, ob
        per[ob_name] = {
            "iou": round(best, 2),
            "height_true_m": round(heights[ob_name], 2),
            "height_error": None if match is None else round(abs(sim[0] * match["height"] / heights[ob_name] - 1.0), 3),
            "frames_in_view": frames_in_view(kept_X, poly, heights[ob_name], video.focal_px),
            "observed_share": None if match is None or match.get("observed_share") is None else round(match["observed_share"], 2),
            "back_inferred": None if match is None else match.get("back_inferred"),
        }
    graded = [v for v in per.values() if v["height_true_m"] > OBSTACLE_TARGETS["min_height_m"] and v["frames_in_view"] >= OBSTACLE_TARGETS["min_frames"]]
    row["obstacles"] = per
    row["footprints"] = len(objects)
    row["walls_found"] = walls_found(report, video.scene.boundary, sim)
    row["walls_reported"] = len(report["walls"])
    row["mean_iou_graded"] = round(float(np.mean([v["iou"] for v in graded])), 3) if graded else None
    ob_misses = []
    if any(v["iou"] < OBSTACLE_TARGETS["min_iou"] for v in graded):
        ob_misses.append("obstacle_iou")
    if graded and row["mean_iou_graded"] < OBSTACLE_TARGETS["mean_iou"]:
        ob_misses.append("mean_iou")
    if any(v["height_error"] is None or v["height_error"] > OBSTACLE_TARGETS["height_error"] for v in graded):
        ob_misses.append("heights")
    if row["walls_found"] < 4:
        ob_misses.append("walls")
    row["obstacle_misses"] = ob_misses
    row["obstacles_ok"] = not ob_misses and not row["refused"]
    # Handled: the twin meets the obstacle targets, or it is refused; never accepted with an obstacle below IoU 0.4.
    row["accepted_bad_obstacle"] = (not row["refused"]) and any(v["iou"] < OBSTACLE_TARGETS["accepted_min_iou"] for v in graded)
    # The same over every obstacle, seen or not (an accepted twin with an obstacle missing is wrong all the same).
    row["accepted_any_bad_obstacle"] = (not row["refused"]) and any(v["iou"] < OBSTACLE_TARGETS["accepted_min_iou"] for v in per.values())
    # An accepted twin whose graded obstacle is more than 10 % off in height says it saw a top it did not see.
    row["accepted_wrong_height"] = (not row["refused"]) and any(v["height_error"] is not None and v["height_error"] > OBSTACLE_TARGETS["height_error"] for v in graded)
    row["obstacles_handled"] = row["obstacles_ok"] or row["refused"]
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
    row["model_right"] = all(row[k] >= bar if k == "registered_fraction" else row[k] <= bar for k, bar in PHONE_TARGETS.items())
    sfm_json = json.loads((twin / "work" / "sfm" / "sfm.json").read_text())
    row["loop_pairs_deleted"] = None if not sfm_json.get("loop_check") else len(sfm_json["loop_check"]["rejected"])
    row["focal_calibrated_px"] = None if not sfm_json.get("focal_calibration") else round(sfm_json["focal_calibration"]["calibrated_focal_px"], 1)
    per_frame = sfm_json.get("focal_per_frame")
    row["focal_per_frame_px"] = None if not per_frame or not per_frame["refined"] else [round(per_frame["min_px"], 1), round(per_frame["max_px"], 1)]
    return row


def _median(values: list[float]) -> float | None:
    import numpy as np

    return round(float(np.median(values)), 4) if values else None


def _min_or_none(values: list[float]) -> float | None:
    return round(min(values), 3) if values else None


def _obstacle_cell(name: str, v: dict) -> str:
    height = "-" if v["height_error"] is None else f"{100 * v['height_error']:.0f} %"
    text = f"{name} {v['iou']:.2f} / {height}"
    if v.get("observed_share") is not None:
        text += f" / {100 * v['observed_share']:.0f} %" + ("*" if v["back_inferred"] else "")
    if not (v["frames_in_view"] >= OBSTACLE_TARGETS["min_frames"] and v["height_true_m"] > OBSTACLE_TARGETS["min_height_m"]):
        text += " (ungraded)"
    return text


def table(rows: list[dict]) -> str:
    """The per-room rows as a markdown table (one line per room and config): the model, then the obstacles."""

    def cell(r: dict) -> str:
        if "registered_fraction" not in r:
            return f"exit 1: {r['failed']} | | | | |"
        scale = f"{100 * r['scale_error']:.1f} %" if r["scale_source"] == "aruco" else "-"
        verdict = "refused: " + ", ".join(r["failed_checks"]) if r["refused"] else ("ok" if r["obstacles_ok"] else "accepted, misses " + ", ".join(r["obstacle_misses"]))
        obs = ", ".join(_obstacle_cell(k, v) for k, v in r["obstacles"].items())
        mean = "-" if r["mean_iou_graded"] is None else f"{r['mean_iou_graded']:.2f}"
        return (f"{100 * r['registered_fraction']:.0f} % / {100 * r['center_error_median_m']:.1f} cm / {r['up_error_deg']:.1f} deg / {scale} | "
                f"{obs} | {mean} | {r['footprints']}/{r['objects']} | {r['walls_found']}/4 ({r['walls_reported']}) | {verdict}")

    lines = ["| room | walk, marker, frames | config | registered / median camera error / up / scale | per obstacle: IoU / height error / observed share (* back inferred) "
             "| mean IoU (graded) | footprints / true | walls found (reported) | verdict |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['room']} | {r['pattern']}, {r['marker']}, {r['frames_rendered']} | {r['config']} | {cell(r)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="*", help="family rooms (default 0-7; none with --phone)")
    parser.add_argument("--hard", type=int, nargs="*", help="hard rooms of issue 26 (reconstruct.synthetic.hard_case; default 0-4; none with --phone)")
    parser.add_argument("--phone", type=int, nargs="*", help=f"family rooms filmed as a phone does (default with the flag alone: {' '.join(map(str, PHONE_ROOMS))})")
    parser.add_argument("--duration", type=float, default=60.0, help="phone videos' length, s (default 60)")
    parser.add_argument("--kept", type=int, help="frames kept from a phone video (default 4 a second)")
    parser.add_argument("--configs", nargs="+", choices=CONFIGS, help="default: before after; with --phone, pre40 today")
    parser.add_argument("--threads", type=int, default=2, help="pycolmap threads (default 2)")
    parser.add_argument("--keep", type=Path, help="keep videos and twins here (a rerun reuses them) instead of a temporary folder")
    args = parser.parse_args(argv)
    phone = None if args.phone is None else (args.phone or list(PHONE_ROOMS))
    seeds = args.seeds if args.seeds is not None else ([] if phone else list(range(8)))
    hard = args.hard if args.hard is not None else ([] if phone else [0, 1, 2, 3, 4])
    names = args.configs or (["pre40", "today"] if phone else ["before", "after"])
    kept = args.kept or int(round(4 * args.duration))

    start = time.perf_counter()
    rows = []
    rooms = [str(s) for s in seeds] + [f"hard{k}" for k in hard] + [f"p{k}" for k in phone or []]
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        for room_id in rooms:
            for row in evaluate_room(room_id, root, names, args.threads, args.duration, kept, cache_rows=args.keep is not None):
                print(json.dumps(row), flush=True)
                rows.append(row)
    args.configs = names
    summary = {"cores": len(os.sched_getaffinity(0)), "threads": args.threads, "seconds": round(time.perf_counter() - start), "targets": TARGETS,
               "obstacle_targets": OBSTACLE_TARGETS, "rooms": rooms}
    if phone:
        summary.update(phone_duration_s=args.duration, phone_kept=kept, phone_targets=PHONE_TARGETS, phone_sfm=PHONE_SFM)
    for name in args.configs:
        mine = [r for r in rows if r["config"] == name]
        graded = [v["iou"] for r in mine if "obstacles" in r for v in r["obstacles"].values()
                  if v["height_true_m"] > OBSTACLE_TARGETS["min_height_m"] and v["frames_in_view"] >= OBSTACLE_TARGETS["min_frames"]]
        summary[name] = {
            "rooms": len(mine),
            "obstacles_ok": sum(r["obstacles_ok"] for r in mine),
            "refused": sum(r["refused"] for r in mine),
            "accepted_with_obstacle_below_0.4": sum(r.get("accepted_bad_obstacle", False) for r in mine),
            "accepted_with_any_obstacle_below_0.4": sum(r.get("accepted_any_bad_obstacle", False) for r in mine),
            "accepted_with_height_error_over_10pct": sum(r.get("accepted_wrong_height", False) for r in mine),
            "graded_obstacles": len(graded),
            "graded_iou_mean": round(sum(graded) / max(len(graded), 1), 3),
            "graded_below_0.5": sum(v < 0.5 for v in graded),
            "walls_found": f"{sum(r.get('walls_found', 0) for r in mine)}/{4 * len(mine)}",
            "footprints_equal_truth": sum(r.get("footprints") == r["objects"] for r in mine),
            "model_right_or_refused": sum(r["model_handled"] for r in mine),
            "models_right": sum(r.get("model_right", False) for r in mine),
            "right_or_refused": sum(r.get("model_right", False) or r["refused"] for r in mine),
            "registered_share_median": _median([r["registered_fraction"] for r in mine if "registered_fraction" in r]),
            "camera_error_median_m": _median([r["center_error_median_m"] for r in mine if "center_error_median_m" in r]),
            "sfm_s": round(sum(r.get("sfm_s", 0.0) for r in mine)),
            "dense_s": round(sum(r.get("dense_s") or 0.0 for r in mine)),
            "seconds": round(sum(r["seconds"] for r in mine)),
        }
    print(json.dumps(summary, indent=1))
    print(table(rows))
    if phone:
        print(" | ".join(
            f"{name}: {s['models_right']}/{s['rooms']} models right (95 % registered, camera error <= 2 cm), {s['right_or_refused']} right or refused, "
            f"{s['refused']} refused; graded IoU mean {s['graded_iou_mean']:.2f}; {s['seconds']} s"
            for name, s in ((n, summary[n]) for n in names)) + f" | whole run {summary['seconds']} s")
        return 0
    print(" | ".join(
        f"{name}: {s['obstacles_ok']}/{s['rooms']} rooms meet the obstacle targets, {s['refused']} refused, {s['accepted_with_obstacle_below_0.4']} accepted with an obstacle "
        f"below IoU 0.4, {s['accepted_with_height_error_over_10pct']} with a height off by over 10 %; graded IoU mean {s['graded_iou_mean']:.2f} ({s['graded_below_0.5']}/{s['graded_obstacles']} below 0.5); walls {s['walls_found']}"
        for name, s in ((n, summary[n]) for n in args.configs)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The boundary figure for two states of one held-out episode, and the boundary-agreement IoU over held-out states.

For each scene's student (default: the shipped ``student:SCENE``) on that scene's dataset:

- the held-out report (``student_edge.report.held_out_report``, the episodes its training held out):
  boundary IoU of the student's untouched set with the teacher's admissible set over a 21 x 21
  (a, omega) grid, intervention precision / recall, action errors;
- one held-out teacher-rollout episode where the human is seen and the teacher intervenes, and
  two of its states: ``human`` (the human in view at t, the largest teacher correction) and
  ``static`` (no human in any history frame, the largest correction: an obstacle binds), each
  drawn with ``student_edge.plots.draw_boundary`` (teacher margin heat map, its zero level, the
  student's eps-boundary, u_nom).

Baselines in the same run: the pass-through filter (leaves everything untouched: its IoU is the
share the admissible set covers of the box) and the teacher relabelling the same states (the
ceiling; below 1 only by the eps band at the boundary).

  python benchmarks/boundary.py                                   # the shipped students, runs/data/<scene>
  python benchmarks/boundary.py --scenes lobby --student runs/student/lobby-r2/student.pt

Writes OUT/boundary.json, OUT/boundary.md and OUT/boundary-<scene>-{human,static}.png.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from student_edge.checkpoint import load_student
from student_edge.plots import boundary_grids, draw_boundary
from student_edge.report import held_out_report, held_out_rows
from teacher_drake.dataset.store import open_dataset


def pick_states(ds, val_rows: np.ndarray) -> tuple[int, dict[str, int]]:
    """(episode, {'human': row, 'static': row}) of the held-out teacher rollout with the most human-visible interventions."""
    rows = set(val_rows.tolist())
    best, best_count = None, -1
    for ep in ds.episodes:
        if ep["rollout"] != "teacher" or ep["start"] not in rows:
            continue
        r = np.arange(ep["start"], ep["stop"])
        count = int(np.count_nonzero(ds.read("visible", r) & ds.read("intervened", r) & ds.read("feasible", r)))
        if count > best_count:
            best, best_count = ep, count
    if best is None or best_count <= 0:
        raise ValueError(f"{ds.folder}: no held-out teacher rollout with a human-visible intervention")
    r = np.arange(best["start"], best["stop"])
    feasible, intervened = ds.read("feasible", r), ds.read("intervened", r)
    change = np.where(feasible, np.linalg.norm(np.nan_to_num(ds.read("u_safe", r)) - ds.read("u_nom", r), axis=1), -1.0)
    seen_now = ds.read("visible", r)
    seen_ever = ds.read("human_visible", r)[:, 0].any(axis=1)
    picks = {}
    for name, mask in (("human", seen_now & intervened & feasible), ("static", ~seen_ever & intervened & feasible)):
        if mask.any():
            picks[name] = int(r[np.argmax(np.where(mask, change, -1.0))])
    return best["index"], picks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", default="outside,lobby,library")
    parser.add_argument("--data", default="runs/data/{scene}", help="dataset folder pattern (default runs/data/{scene})")
    parser.add_argument("--student", default="student:{scene}", help="checkpoint pattern (default the shipped student:{scene})")
    parser.add_argument("--boundary-states", type=int, default=128, help="held-out states scored on the grid (default 128)")
    parser.add_argument("--out", default="runs/benchmarks/boundary")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    results = []
    for scene in args.scenes.split(","):
        spec, data = args.student.format(scene=scene), args.data.format(scene=scene)
        rows = held_out_report(spec, data, boundary_states=args.boundary_states)
        net, meta = load_student(spec)
        ds = open_dataset(data)
        val_rows, how = held_out_rows(meta, ds)
        episode, picks = pick_states(ds, val_rows)
        figures = {}
        for name, row in picks.items():
            g = boundary_grids(net, ds, row, grid=121)
            step = row - ds.episodes[episode]["start"]
            title = f"{scene}, held-out episode {episode} ({ds.episodes[episode]['nominal']}), t = {0.1 * step:.1f} s, v = {g['speed']:.2f} m/s: {name}"
            figures[name] = str(draw_boundary(g, out / f"boundary-{scene}-{name}.png", title))
        by = {r["filter"]: r for r in rows}
        results.append(
            {
                "scene": scene,
                "student": spec,
                "held_out": how,
                "states": by["student"]["states"],
                **{f"{f}_{k}": by[f].get(k) for f in by for k in ("boundary_iou", "precision", "recall", "action_error_intervened", "action_error_untouched")},
                "episode": episode,
                "states_drawn": picks,
                "figures": figures,
            }
        )
    (out / "boundary.json").write_text(json.dumps(results, indent=2))
    head = "| scene | held-out states | boundary IoU student | pass-through | teacher (ceiling) | P | R | err. intervened | err. untouched |"
    lines = [head, "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        lines.append(
            f"| {r['scene']} | {r['states']} | {r['student_boundary_iou']:.3f} | {r['passthrough_boundary_iou']:.3f} | {r['teacher_boundary_iou']:.3f} | "
            f"{r['student_precision']:.3f} | {r['student_recall']:.3f} | {r['student_action_error_intervened']:.3f} | {r['student_action_error_untouched']:.3f} |"
        )
    (out / "boundary.md").write_text("\n".join(lines) + "\n")
    print(json.dumps(results, indent=2))
    line = ", ".join(f"{r['scene']} {r['student_boundary_iou']:.2f} (pass-through {r['passthrough_boundary_iou']:.2f}, teacher {r['teacher_boundary_iou']:.2f})" for r in results)
    print(f"boundary IoU over held-out states ({time.perf_counter() - start:.0f} s): {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Does the student hold still where its teacher does (issue 36)? The teacher and students on the same validation trials.

Baseline (what the numbers are compared with): the teacher, on the same trials. Issue 36 asks, on >= 60
validation trials per nominal, ``forward``'s static-collision share S within 10 points of the teacher's and the
expert's SR no worse than today's (shipped) student's, both with 95 % Wilson intervals. Beside the table: the
stopping error per student and nominal (``dcbf.evaluation.stopping``: teacher static clearance - student static
clearance per trial, m; the share beyond the teacher's clearance is where the student touches what its teacher
kept clear of).

  python benchmarks/hold_still.py --students shipped=student,new=onnx:runs/distill/lobby/filter.onnx
  python benchmarks/hold_still.py --trials 60 --nominals forward,expert,il --workers 2

Validation trials (``--validation``, the default) are the ones to choose on; ``--eval`` draws evaluation trials.
Writes OUT/hold_still.json and .md; prints the JSON and a one-line verdict.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path

from dcbf.evaluation.closed_loop import evaluate, markdown_table, write_json
from dcbf.evaluation.metrics import format_rate
from dcbf.evaluation.stopping import stopping_errors, stopping_summary


def named_specs(text: str) -> dict[str, str]:
    """'shipped=student,new=onnx:a.onnx' -> {'shipped': 'student', 'new': 'onnx:a.onnx'}."""
    out = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, spec = part.partition("=")
        if not sep or not name or not spec:
            raise SystemExit(f"--students: expected NAME=SPEC entries, got {part!r}")
        out[name] = spec
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="lobby")
    parser.add_argument("--nominals", default="forward,expert,il")
    parser.add_argument("--students", default="shipped=student", help="NAME=SPEC,... (SPEC: student, onnx:PATH)")
    parser.add_argument("--teacher", default="teacher", help="the teacher's filter spec (e.g. teacher:static_clearance=0.1)")
    parser.add_argument("--trials", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval", action="store_true", help="evaluation trials instead of validation trials")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", default="runs/benchmarks/hold_still")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    students = named_specs(args.students)
    names = {args.teacher: "teacher", **{spec: name for name, spec in students.items()}}
    nominals = args.nominals.split(",")
    start = time.perf_counter()
    cells = evaluate(args.scene, nominals, list(names), trials=args.trials, seed=args.seed, num_workers=args.workers,
                     quiet=args.quiet, trial_set="eval" if args.eval else "validation")
    results = [replace(r, filter=names[r.filter]) for r in cells]
    by = {(r.nominal, r.filter): r for r in results}
    from teacher_drake.cbf.teacher import TeacherConfig
    from dcbf.evaluation.filters import teacher_overrides

    clearance = teacher_overrides(args.teacher.partition(":")[2]).get("static_clearance", TeacherConfig().static_clearance)
    stopping = {
        name: {nom: stopping_summary(stopping_errors(by[(nom, "teacher")].per_trial, by[(nom, name)].per_trial), clearance) for nom in nominals}
        for name in students
    }
    out = Path(args.out)
    write_json(results, out / "hold_still.json")
    table = markdown_table(results)
    (out / "hold_still.md").write_text(table + "\n")
    print(table, file=sys.stderr)
    rows = {f"{r.nominal}/{r.filter}": {k: r.metrics[k] for k in ("SR", "CFR", "S", "D", "TO")} | {"ci95": {k: list(v) for k, v in r.intervals.items()}} for r in results}
    print(json.dumps({"scene": args.scene, "trials": args.trials, "seed": args.seed, "trial_set": "eval" if args.eval else "validation",
                      "teacher_clearance_m": clearance, "wall_s": time.perf_counter() - start, "cells": rows, "stopping_error": stopping}, indent=1))
    parts = []
    for name in ["teacher", *students]:
        bits = []
        if ("forward", name) in by:
            r = by[("forward", name)]
            bits.append(f"forward S {format_rate(r.metrics['S'], r.intervals['S'])} %")
        if ("expert", name) in by:
            r = by[("expert", name)]
            bits.append(f"expert SR {format_rate(r.metrics['SR'], r.intervals['SR'])} %")
        if name in stopping and "forward" in stopping[name] and stopping[name]["forward"]["trials"]:
            s = stopping[name]["forward"]
            bits.append(f"stop err p50 {100 * s['p50_m']:.1f} / p95 {100 * s['p95_m']:.1f} cm, {100 * s['beyond_clearance_share']:.0f} % beyond")
        parts.append(f"{name}: " + ", ".join(bits))
    print(f"hold still ({args.scene}, {args.trials} {'evaluation' if args.eval else 'validation'} trials): " + "; ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())

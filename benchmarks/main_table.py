"""The published main table in our world: scenes x nominal policies x safety filters on identical trials.

Baseline (what the numbers are compared with): the published evaluation (100 trials per
cell), where the privileged teacher raised the mean SR from 48.9 % to 76.8 % and CFR from
53.0 % to 91.5 %, and the RGB student came within 2.8 SR and 5.4 CFR points of the teacher.
Our targets: teacher above none in SR, CFR and m for every nominal policy; the student
within 3 points of the teacher's mean SR and CFR and above the unfiltered CFR in every cell.

Filters default to none, teacher and the shipped student (run through the ONNX runtime,
exactly what the robot runs); `--baselines` adds safer-splat and nerf-cbf. `--vint MODEL`
adds a ViNT-style nominal policy.

  python benchmarks/main_table.py                        # 10 trials per cell, seed 0
  python benchmarks/main_table.py --trials 100 --baselines
  python benchmarks/main_table.py --trials 100 --baselines --baseline-trials 30   # as the README's table

Every rate carries its 95 % Wilson interval (``dcbf.evaluation.metrics``): per cell as in
`dcbf eval`, and for each filter's mean over the cells from the pooled trials (every cell has the
same trial count, so the mean rate is the pooled rate). At 100 trials per cell the interval of a
cell is about +-9 points, of a mean over 9 cells about +-3.

Writes OUT/main_table.json (one object per cell, as `dcbf eval --json`), OUT/main_table.md (the
per-cell table, then the means) and prints the JSON summary and a one-line verdict.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from dcbf.evaluation.closed_loop import EvalResult, evaluate, markdown_table, read_json, write_json
from dcbf.evaluation.metrics import format_rate, pooled_interval

SCENES = ("outside", "lobby", "library")
BASELINES = ("safer-splat", "nerf-cbf")


def summarise(results: list[EvalResult]) -> dict:
    """Mean SR / CFR / m per filter over all cells, the student-teacher gaps and the cells where a target fails."""
    by_filter: dict[str, list[EvalResult]] = {}
    for r in results:
        by_filter.setdefault(r.filter, []).append(r)
    means = {f: {k: float(np.mean([r.metrics[k] for r in rs])) for k in ("SR", "CFR", "margin_m", "D")} for f, rs in by_filter.items()}
    pooled = {f: pooled_intervals(rs) for f, rs in by_filter.items()}
    cell = {(r.scene, r.nominal, r.filter): r.metrics for r in results}
    out: dict = {"mean": means, "mean_ci95": pooled, "cells": len({(r.scene, r.nominal) for r in results})}
    if "teacher" in means and "none" in means:
        out["teacher_not_above_none"] = [
            f"{s}/{n}" for (s, n, f) in cell if f == "teacher" and not (cell[(s, n, "teacher")]["CFR"] > cell[(s, n, "none")]["CFR"])
        ]
    if "student" in means and "teacher" in means:
        out["student_gap_SR_points"] = 100 * (means["teacher"]["SR"] - means["student"]["SR"])
        out["student_gap_CFR_points"] = 100 * (means["teacher"]["CFR"] - means["student"]["CFR"])
    if "student" in means and "none" in means:
        out["student_CFR_not_above_none"] = [
            f"{s}/{n}" for (s, n, f) in cell if f == "student" and not (cell[(s, n, "student")]["CFR"] > cell[(s, n, "none")]["CFR"])
        ]
    return out


def pooled_intervals(results: list[EvalResult]) -> dict[str, list[float]]:
    """95 % Wilson interval of SR, CFR and D over all trials of ``results`` pooled (fractions)."""
    return {k: list(pooled_interval((r.metrics[k], r.trials) for r in results)) for k in ("SR", "CFR", "D")}


def means_table(summary: dict) -> str:
    """Mean rates per filter over the cells with their pooled 95 % Wilson interval, percent."""
    lines = ["| filter | mean SR (%) | mean CFR (%) | mean m (m) | mean D (%) |", "|---|---:|---:|---:|---:|"]
    for f, m in summary["mean"].items():
        ci = summary["mean_ci95"][f]
        lines.append(f"| {f} | {format_rate(m['SR'], ci['SR'])} | {format_rate(m['CFR'], ci['CFR'])} | {m['margin_m']:.2f} | {format_rate(m['D'], ci['D'])} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", default=",".join(SCENES), help="comma-separated scenes")
    parser.add_argument("--nominals", default="il,rl,forward", help="comma-separated nominal policies (default il,rl,forward)")
    parser.add_argument("--filters", default="none,teacher,student", help="comma-separated filters")
    parser.add_argument("--baselines", action="store_true", help="add safer-splat and nerf-cbf")
    parser.add_argument("--vint", default=None, help="a ViNT-style model file: adds vint:MODEL to the nominal policies")
    parser.add_argument("--trials", type=int, default=10, help="trials per cell (published: 100)")
    parser.add_argument("--baseline-trials", type=int, default=None,
                        help="trials per cell for safer-splat and nerf-cbf (default --trials; their episodes cost 2-3x the others')")
    parser.add_argument("--seed", type=int, default=0, help="evaluation trial seed")
    parser.add_argument("--workers", type=int, default=None, help="parallel episodes (default all cores)")
    parser.add_argument("--out", default="runs/benchmarks/main_table", help="output folder")
    parser.add_argument("--reuse", action="append", default=[], metavar="JSON",
                        help="an earlier main_table.json (or `dcbf eval --json` file) whose cells of the same scene, nominal, filter, trials and seed "
                             "are taken instead of rerun (named in the output); repeatable. Not for 'student' after the shipped student changed")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("dcbf.progress").setLevel(logging.INFO)  # a log (not a terminal) still shows how far each scene got
    nominals = args.nominals.split(",") + ([f"vint:{args.vint}"] if args.vint else [])
    filters = args.filters.split(",") + (list(BASELINES) if args.baselines else [])
    trials = {f: args.baseline_trials if f in BASELINES and args.baseline_trials else args.trials for f in filters}
    out = Path(args.out)
    start = time.perf_counter()
    reusable = {(r.scene, r.nominal, r.filter, r.trials, r.seed): r for path in args.reuse for r in read_json(path) if r.trial_set == "eval"}
    results: list[EvalResult] = []
    reused = []
    for scene in args.scenes.split(","):
        cached = {(n, f): reusable.get((scene, n, f, trials[f], args.seed)) for n in nominals for f in filters}
        todo = [f for f in filters if any(cached[(n, f)] is None for n in nominals)]
        for count in sorted({trials[f] for f in todo}, reverse=True):
            group = [f for f in todo if trials[f] == count]
            fresh = evaluate(scene, nominals, group, trials=count, seed=args.seed, num_workers=args.workers, quiet=args.quiet)
            cached.update({(r.nominal, r.filter): r for r in fresh})
        results += [cached[(n, f)] for n in nominals for f in filters]
        reused += [f"{scene}/{n}/{f}" for n in nominals for f in filters if f not in todo]
    wall = time.perf_counter() - start
    write_json(results, out / "main_table.json")
    # Episodes dominate the wall time, so it scales with the trial count (start-up, a few seconds per scene, aside);
    # with two trial counts the filters' episode costs differ and no single factor projects it.
    projected = wall * 100 / args.trials if len(set(trials.values())) == 1 else None
    summary = {"trials": args.trials, "baseline_trials": trials.get(BASELINES[0], args.trials), "seed": args.seed, "wall_s": wall, "projected_wall_s_100_trials": projected, "reused_cells": reused,
               "reused_from": args.reuse, **summarise(results)}
    table = markdown_table(results) + "\n\n" + means_table(summary)
    (out / "main_table.md").write_text(table + "\n")
    print(table, file=sys.stderr)
    print(json.dumps(summary, indent=2))
    m = summary["mean"]
    ci = summary["mean_ci95"]
    line = " | ".join(
        f"{f}: SR {100 * v['SR']:.1f} [{100 * ci[f]['SR'][0]:.1f}, {100 * ci[f]['SR'][1]:.1f}] CFR {100 * v['CFR']:.1f} [{100 * ci[f]['CFR'][0]:.1f}, {100 * ci[f]['CFR'][1]:.1f}]"
        for f, v in m.items()
    )
    gap = f"; student gap SR {summary['student_gap_SR_points']:.1f} / CFR {summary['student_gap_CFR_points']:.1f} points (published 2.8 / 5.4)" if "student_gap_SR_points" in summary else ""
    again = f" ({len(reused)} cells reused from {', '.join(args.reuse)}, wall time of the rest)" if reused else ""
    counts = f"{args.trials} trials" + (f" ({summary['baseline_trials']} for the baselines)" if projected is None else "")
    scale = f" (100 trials: ~{projected / 3600:.1f} h)" if projected is not None else ""
    print(f"main table, {summary['cells']} cells x {counts} in {wall:.0f} s{again}{scale}: {line}{gap}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

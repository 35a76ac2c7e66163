"""The margin ablation: the teacher (and, given one, a student) with and without the human's uncertainty margin.

Baseline (what the numbers are compared with): the published ablation, where removing the
margin (beta = 0) raised the teacher's human collisions from 7.3 % to 12.1 %. Here the
teacher runs as ``teacher`` (beta = 1) and ``teacher-nomargin`` (beta = 0) on identical
trials; ``--student`` adds a student distilled from the teacher with the margin (the shipped
one, or ``--student-margin PATTERN``), and ``--student-nomargin PATTERN`` a student distilled
from beta = 0 labels (``dcbf train --relabel beta=0``); a PATTERN is an exported ONNX file, with
``{scene}`` replaced by each scene's name.

  python benchmarks/margin_ablation.py                       # 3 scenes x il,forward, 10 trials
  python benchmarks/margin_ablation.py --trials 100 --nominals il,rl,forward
  python benchmarks/margin_ablation.py --student --student-margin runs/student/{scene}-r1/filter.onnx \
      --student-nomargin runs/student/{scene}-r1-nomargin/filter.onnx     # matched students

Writes OUT/margin_ablation.json and .md; prints the JSON summary and a one-line verdict
(D share and CFR per filter, averaged over the cells).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dcbf.evaluation.closed_loop import evaluate, markdown_table, write_json
from dcbf.evaluation.metrics import format_rate, pooled_interval


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", default="outside,lobby,library")
    parser.add_argument("--nominals", default="il,forward")
    parser.add_argument("--student", action="store_true", help="also run a student distilled with the margin (default the shipped one)")
    parser.add_argument("--student-margin", default=None, help="ONNX file pattern ({scene}) of the student distilled with the margin (default: the shipped student)")
    parser.add_argument("--student-nomargin", default=None, help="ONNX file pattern ({scene}) of a student distilled from beta = 0 labels")
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", default="runs/benchmarks/margin_ablation")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    names = {"teacher": "teacher", "teacher-nomargin": "teacher-nomargin"}
    if args.student:
        names["student"] = f"onnx:{args.student_margin}" if args.student_margin else "student"
    if args.student_nomargin:
        names["student-nomargin"] = f"onnx:{args.student_nomargin}"
    filters = list(names)
    start = time.perf_counter()
    results = []
    for scene in args.scenes.split(","):
        specs = [spec.replace("{scene}", scene) for spec in names.values()]
        cells = evaluate(scene, args.nominals.split(","), specs, trials=args.trials, seed=args.seed, num_workers=args.workers, quiet=args.quiet)
        label = dict(zip(specs, filters))
        results += [replace(r, filter=label[r.filter]) for r in cells]
    out = Path(args.out)
    write_json(results, out / "margin_ablation.json")
    table = markdown_table(results)
    (out / "margin_ablation.md").write_text(table + "\n")
    print(table, file=sys.stderr)
    summary = {
        f: {k: float(np.mean([r.metrics[k] for r in results if r.filter == f])) for k in ("D", "CFR", "SR")} for f in filters
    }
    ci95 = {f: {k: list(pooled_interval((r.metrics[k], r.trials) for r in results if r.filter == f)) for k in ("D", "CFR", "SR")} for f in filters}
    print(json.dumps({"trials": args.trials, "seed": args.seed, "wall_s": time.perf_counter() - start, "mean": summary, "mean_ci95": ci95}, indent=2))
    line = "; ".join(f"{f}: D {format_rate(v['D'], ci95[f]['D'])} %, CFR {format_rate(v['CFR'], ci95[f]['CFR'])} %" for f, v in summary.items())
    print(f"margin ablation ({len(results) // len(filters)} cells x {args.trials} trials): {line} (published teacher D 7.3 -> 12.1 % without margin)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

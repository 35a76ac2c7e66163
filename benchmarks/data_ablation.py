"""The data ablation: per-nominal vs mixed training data, with vs without augmentation.

Baseline (what the numbers are compared with): the published ablation, whose full student
(mixed data, augmented) reached a mean SR / CFR of 74.0 / 86.1 %, above every per-nominal
or unaugmented variant. Here, for one scene's dataset, four students are trained with
identical settings and seeds:

- ``mixed+aug``: every source, augmented (the shipped recipe);
- ``mixed``: every source, the logged command of each state only (``--no-augment``);
- ``<nominal>+aug`` / ``<nominal>``: one nominal policy's rollouts only (``--sources``);

then each is exported and evaluated (through the ONNX runtime) with every nominal policy of
the dataset on identical trials, and its held-out metrics are read from its training report.

  python benchmarks/data_ablation.py runs/data/lobby --per-nominal il --epochs 6 --trials 10

Writes OUT/data_ablation.json and .md and prints the JSON and a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from dcbf.evaluation.closed_loop import evaluate
from dcbf.evaluation.metrics import format_rate, pooled_interval
from export.writer import export_student
from student_edge.train import TrainConfig, train
from teacher_drake.dataset.store import open_dataset


def variants(per_nominal: str) -> dict[str, dict]:
    return {
        "mixed+aug": {},
        "mixed": {"augment": False},
        f"{per_nominal}+aug": {"sources": per_nominal},
        per_nominal: {"sources": per_nominal, "augment": False},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset", help="a collected and augmented dataset folder")
    parser.add_argument("--per-nominal", default="il", help="the nominal policy of the per-nominal variants")
    parser.add_argument("--epochs", type=int, default=6)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed (training uses seed 0 for every variant)")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", default="runs/benchmarks/data_ablation")
    args = parser.parse_args(argv)
    ds = open_dataset(args.dataset)
    scene = ds.meta["config"]["collect"]["scene"]
    nominals = list(ds.meta["config"]["collect"]["nominals"])
    out = Path(args.out)
    rows = []
    start = time.perf_counter()
    for name, overrides in variants(args.per_nominal).items():
        run = out / name
        ckpt = train([args.dataset], run, TrainConfig(epochs=args.epochs, threads=args.threads, **overrides), resume=(run / "last.pt").is_file(), quiet=True)
        onnx = export_student(ckpt, run / "filter.onnx").reports["fp32"].path
        results = evaluate(scene, nominals, [f"onnx:{onnx}"], trials=args.trials, seed=args.seed, num_workers=args.workers, quiet=True)
        report = json.loads((run / "report.json").read_text())
        rows.append(
            {
                "variant": name,
                "SR": float(np.mean([r.metrics["SR"] for r in results])),
                "CFR": float(np.mean([r.metrics["CFR"] for r in results])),
                "ci95": {k: list(pooled_interval((r.metrics[k], r.trials) for r in results)) for k in ("SR", "CFR")},
                "per_nominal": {r.nominal: {"SR": r.metrics["SR"], "CFR": r.metrics["CFR"]} for r in results},
                "held_out": report["held_out"],
            }
        )
    out.mkdir(parents=True, exist_ok=True)
    (out / "data_ablation.json").write_text(json.dumps(rows, indent=2))
    table = ["| variant | SR (%) | CFR (%) |", "|---|---:|---:|"] + [
        f"| {r['variant']} | {format_rate(r['SR'], r['ci95']['SR'])} | {format_rate(r['CFR'], r['ci95']['CFR'])} |" for r in rows
    ]
    (out / "data_ablation.md").write_text("\n".join(table) + "\n")
    print(json.dumps(rows, indent=2))
    line = ", ".join(f"{r['variant']} SR {100 * r['SR']:.0f} / CFR {100 * r['CFR']:.0f}" for r in rows)
    print(f"data ablation in {scene} ({time.perf_counter() - start:.0f} s, {args.trials} trials x {len(nominals)} nominals): {line} (published full student 74.0 / 86.1)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

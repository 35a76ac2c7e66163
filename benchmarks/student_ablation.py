"""The safe-set student against the published MLP, ingredient by ingredient, on identical data, epochs and trials.

Variants (``TrainConfig`` fields over the defaults; every other setting, the data, the held-out episodes, the
epochs and the seeds are the same):

- ``mlp-published`` (the baseline): the mlp head trained as published: the stored augmented samples, every
  sample alike, states by frequency, infeasible states dropped, no auxiliary targets;
- ``mlp``: the mlp head with the new targets (fresh candidates, fallback labels, weights, auxiliary heads);
- ``safe-set``: the safe-set head with every new ingredient (the defaults);
- ``safe-set-noset``: without the set loss (the projection loss alone);
- ``safe-set-noaux``: without the privileged auxiliary targets;
- ``safe-set-drop``: with ``--infeasible drop``.

For each: ``train`` (resumed where a run folder holds one), the held-out metrics on the same held-out states
(precision, recall and errors on all samples and on the logged commands alone, the logged ones with the teacher's
fallback for infeasible states; boundary IoU beside the teacher's ceiling and the pass-through floor), the ONNX
export (checked), and the closed loop (``--trials`` per cell, ``--eval-seed``; none and teacher beside every
student, same trials) with 95 % Wilson intervals for SR, CFR, D and S.

    python benchmarks/student_ablation.py runs/data/lobby --out runs/ablation --epochs 4 --threads 1 \\
        --scene lobby --nominals expert,il,forward --trials 20 --eval-seed 0 [--variants mlp-published,safe-set]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

PUBLISHED = {"fresh_candidates": 0, "infeasible": "drop", "logged_share": 0.0, "decisive_weight": 1.0, "rest_weight": 1.0, "aux_weight": 0.0}
VARIANTS: dict[str, dict] = {
    "mlp-published": {"model": {}, **PUBLISHED},
    "mlp": {"model": {}},
    "safe-set": {"model": {"head": "safe-set"}},
    "safe-set-noset": {"model": {"head": "safe-set"}, "set_weight": 0.0},
    "safe-set-noaux": {"model": {"head": "safe-set"}, "aux_weight": 0.0},
    "safe-set-drop": {"model": {"head": "safe-set"}, "infeasible": "drop"},
}
BASELINE = "mlp-published"
HELD_OUT_KEYS = (
    "logged_precision", "logged_recall", "logged_action_error_intervened", "logged_action_error_untouched", "logged_mse",
    "precision", "recall", "action_error_intervened", "action_error_untouched", "mse", "boundary_iou",
)


def rates(per_trial: list[dict]) -> dict:
    """SR, CFR, D, S with their 95 % Wilson intervals (``dcbf.evaluation.metrics``), in %."""
    from dcbf.evaluation.metrics import wilson_interval

    outcomes = [t["outcome"] for t in per_trial]
    n = len(outcomes)
    counts = {"SR": outcomes.count("success"), "CFR": sum(o not in ("S", "D") for o in outcomes), "D": outcomes.count("D"), "S": outcomes.count("S")}
    return {k: {"pct": 100.0 * c / n, "ci95": [100.0 * x for x in wilson_interval(c, n)], "count": c, "trials": n} for k, c in counts.items()}


def train_variant(name: str, datasets: list[str], out: Path, epochs: int, threads: int, max_minutes: float | None) -> Path:
    from student_edge.train import TrainConfig, train

    student = out / name / "student.pt"
    if student.exists():
        return student
    overrides = VARIANTS[name]
    config = TrainConfig(epochs=epochs, threads=threads, **overrides)
    return train(datasets, out / name, config, resume=(out / name / "last.pt").exists(), quiet=True, max_minutes=max_minutes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("datasets", nargs="+")
    parser.add_argument("--out", required=True, help="folder of the runs (one per variant) and results.json")
    parser.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, from {', '.join(VARIANTS)}")
    parser.add_argument("--epochs", type=int, default=6)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--max-minutes", type=float, default=None, help="per variant: stop training early, keeping the best epoch")
    parser.add_argument("--scene", default="lobby")
    parser.add_argument("--nominals", default="expert,il,rl,forward")
    parser.add_argument("--trials", type=int, default=20, help="closed-loop trials per cell (0: held-out metrics only)")
    parser.add_argument("--eval-seed", type=int, default=0, help="closed-loop trial seed (0: reported; 1: validation)")
    parser.add_argument("--boundary-states", type=int, default=128)
    args = parser.parse_args(argv)
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()

    from export.writer import export_student
    from student_edge.checkpoint import load_student
    from student_edge.evaluate import EvalConfig, evaluate
    from student_edge.train import TrainConfig, make_split, open_datasets

    datasets = open_datasets(args.datasets)
    split = make_split(datasets, TrainConfig())  # every variant holds out the same episodes (same split seed)
    val_rows = split.rows(datasets, "val")
    eval_config = EvalConfig(boundary_states=args.boundary_states)
    held_out, reports, files = {}, {}, {}
    for f in ("passthrough", "teacher"):
        held_out[f] = {k: v for k, v in evaluate(datasets, val_rows, filter_name=f, config=eval_config).items() if k in HELD_OUT_KEYS}
    for name in names:
        student = train_variant(name, args.datasets, out, args.epochs, args.threads, args.max_minutes)
        net, meta = load_student(student)
        held_out[name] = {k: v for k, v in evaluate(datasets, val_rows, net=net, config=eval_config).items() if k in HELD_OUT_KEYS}
        report = meta["report"]
        reports[name] = {"epochs_done": report["epochs_done"], "best_epoch": report["best_epoch"], "wall_s": report["wall_s"], "states_per_s": report["states_per_s"],
                         "train_states": report["train_states"], "val_states": report["val_states"], "head": net.config.head}
        onnx_path = out / name / "filter.onnx"
        if not onnx_path.exists():
            export_student(student, onnx_path, dataset=args.datasets[0])
        files[name] = onnx_path

    closed_loop = {}
    if args.trials > 0:
        from dcbf.evaluation.closed_loop import evaluate as closed_loop_eval

        cache = out / f"closed_loop_seed{args.eval_seed}_{args.trials}.json"
        done = json.loads(cache.read_text()) if cache.exists() else {}
        filters = {"none": "none", "teacher": "teacher", **{n: f"onnx:{files[n]}" for n in names}}
        for nominal in [n.strip() for n in args.nominals.split(",")]:  # run only the (nominal, filter) cells not cached
            todo = [label for label in filters if nominal not in done.get(label, {})]
            if not todo:
                continue
            results = closed_loop_eval(args.scene, [nominal], [filters[label] for label in todo], trials=args.trials, seed=args.eval_seed, num_workers=1, quiet=True)
            by_filter = {filters[label]: label for label in todo}
            for r in results:
                done.setdefault(by_filter[r.filter], {})[r.nominal] = {"rates": rates(r.per_trial), "m": r.metrics.get("m"), "T": r.metrics.get("T")}
            cache.write_text(json.dumps(done, indent=1))
        closed_loop = done

    summary = {
        "datasets": args.datasets,
        "baseline": BASELINE,
        "epochs": args.epochs,
        "threads": args.threads,
        "held_out_states": int(sum(r.size for r in val_rows)),
        "held_out": held_out,
        "training": reports,
        "closed_loop": {"scene": args.scene, "seed": args.eval_seed, "trials_per_cell": args.trials, "results": closed_loop},
        "wall_s": time.perf_counter() - started,
    }
    (out / f"results_seed{args.eval_seed}.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))
    fmt = lambda x: "n/a" if x is None else f"{x:.3f}"  # noqa: E731
    parts = [f"{n}: logged P {fmt(held_out[n]['logged_precision'])} R {fmt(held_out[n]['logged_recall'])} MSE {fmt(held_out[n]['logged_mse'])} IoU {fmt(held_out[n]['boundary_iou'])}" for n in names]
    line = f"student_ablation[{args.scene}, {args.epochs} epochs, baseline {BASELINE}]: " + "; ".join(parts) + f"; teacher IoU {fmt(held_out['teacher']['boundary_iou'])}"
    for label, by_nominal in closed_loop.items():
        line += f"; {label} CFR " + "/".join(f"{v['rates']['CFR']['pct']:.0f}" for v in by_nominal.values())
    print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The data-size curve: one student recipe trained on nested shares of one dataset, scored on identical held-out
episodes and identical closed-loop trials.

Baseline (what the numbers are compared with): the smallest share in the same run (and the pass-through and
teacher rows on the same trials); the published student was trained on 1.5 M transitions per scene.

For each share f of the training episodes (``TrainConfig.data_fraction``: nested subsets, the held-out episodes
the same for every share) a student is trained with the same compute: epochs = round(budget / training states),
so every share sees about ``--state-visits`` states in all (``--patience 0``, the distill recipe's: no share stops
early) and the curve measures data, not training time
(``--epochs N`` instead trains every share for N epochs: the recipe as it is, on less data). Each
student is exported (checked) and run through the ONNX runtime in closed loop with every nominal policy on the
same ``--trials`` evaluation trials (seed ``--seed``), beside none and the teacher. Run folders are reused
(``dcbf train --resume``) when they hold the same training config, so an interrupted run continues.

    python benchmarks/data_size.py runs/data/lobby-250k --fractions 0.1,0.3,1 --state-visits 420000 --head safe-set \\
        --nominals expert,il,rl,forward --trials 20 --out runs/data_size/lobby
    python benchmarks/data_size.py runs/distill/library-s4/collect/data --fractions 0.25,0.5,1 --state-visits 508000 --head mlp \\
        --grid-stride 4 --rest-hold 0.1 --threads 2 --trials 20 --workers 2 --out runs/data_size/library-s4   # the distill recipe's model

Writes OUT/data_size.json and OUT/data_size.md and prints the JSON and a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

HELD_OUT_KEYS = ("logged_precision", "logged_recall", "logged_mse", "precision", "recall", "action_error_intervened", "action_error_untouched", "boundary_iou")


def epochs_for(state_visits: int, train_states: int) -> int:
    """Epochs that make ``train_states`` states per epoch about ``state_visits`` in all (at least 1)."""
    if train_states < 1:
        raise ValueError(f"no training states (got {train_states})")
    return max(1, round(state_visits / train_states))


def _same_recipe(train_config: dict) -> dict:
    """A training config as JSON with the model's head spelled out ('mlp' when not given, as ``StudentConfig``)."""
    record = json.loads(json.dumps(train_config))
    record["model"] = {"head": "mlp", **record.get("model", {})}
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset", help="a collected (and augmented) dataset folder")
    parser.add_argument("--fractions", default="0.1,0.3,1", help="shares of the training episodes, comma-separated")
    parser.add_argument("--state-visits", type=int, default=420_000, help="training states seen per share, in all (sets the epochs)")
    parser.add_argument("--epochs", type=int, default=None, help="the same epochs for every share instead (the recipe as it is, on less data)")
    parser.add_argument("--full-every", type=int, default=0, metavar="K",
                        help="TrainConfig.full_every: also score every held-out state after every K-th epoch (the best-epoch check of the subsample)")
    parser.add_argument("--patience", type=int, default=0, help="TrainConfig.patience (default 0: every share trains all its epochs, so the compute is equal)")
    parser.add_argument("--head", choices=("mlp", "safe-set"), default="safe-set")
    parser.add_argument("--grid-stride", type=int, choices=(4, 8), default=None, help="the encoder's last grid stride, px (StudentConfig.grid_stride; default: the model's)")
    parser.add_argument("--rest-hold", type=float, default=None, help="StudentConfig.rest_hold, m/s^2 (default: the model's)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--nominals", default="expert,il,rl,forward")
    parser.add_argument("--trials", type=int, default=20, help="closed-loop trials per (nominal, filter); 0: held-out metrics only")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--only-train", type=float, default=None, help="train this one share and stop (to run the shares in parallel)")
    parser.add_argument("--out", default="runs/data_size")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    fractions = [float(f) for f in args.fractions.split(",") if f.strip()]
    if not fractions or any(not 0.0 < f <= 1.0 for f in fractions):
        parser.error(f"fractions must lie in (0, 1], got {args.fractions}")

    from dcbf.evaluation.closed_loop import evaluate
    from dcbf.evaluation.metrics import format_rate, pooled_interval
    from export.writer import export_student
    from student_edge.train import TrainConfig, make_split, open_datasets, train

    datasets = open_datasets([args.dataset])
    scene = datasets[0].meta["config"]["collect"]["scene"]
    out = Path(args.out)
    start = time.perf_counter()
    runs = {}
    model = {"head": args.head, **({"grid_stride": args.grid_stride} if args.grid_stride is not None else {}),
             **({"rest_hold": args.rest_hold} if args.rest_hold is not None else {})}
    for f in fractions if args.only_train is None else [args.only_train]:
        probe = TrainConfig(data_fraction=f)
        split = make_split(datasets, probe)
        train_states = int(sum(r.size for r in split.rows(datasets, "train")))
        epochs = args.epochs if args.epochs is not None else epochs_for(args.state_visits, train_states)
        config = TrainConfig(data_fraction=f, epochs=epochs, patience=args.patience, full_every=args.full_every, threads=args.threads, model=model)
        folder = out / f"f{f:g}"
        recorded = folder / "config.json"
        if recorded.is_file() and _same_recipe(json.loads(recorded.read_text())["train"]) != _same_recipe(config.to_dict()):
            raise SystemExit(f"{folder} holds a run of another config; remove it or choose another --out")
        finished = (folder / "report.json").is_file() and (folder / "student.pt").is_file()  # train writes the report last
        checkpoint = folder / "student.pt" if finished else train([args.dataset], folder, config, resume=(folder / "last.pt").is_file(), quiet=False)
        runs[f] = {"folder": folder, "checkpoint": checkpoint, "epochs": config.epochs, "train_states": train_states}
    if args.only_train is not None:
        return 0

    rows = []
    for f, run in runs.items():
        onnx = run["folder"] / "filter.onnx"
        if not onnx.is_file():
            export_student(run["checkpoint"], onnx, dataset=args.dataset)
        report = json.loads((run["folder"] / "report.json").read_text())
        rows.append({"fraction": f, "train_states": run["train_states"], "train_episodes": report["train_episodes"], "val_states": report["val_states"],
                     "best_epoch_check": report.get("best_epoch_check"),
                     "epochs": run["epochs"], "best_epoch": report["best_epoch"], "wall_s": report["wall_s"], "states_per_s": report["states_per_s"],
                     "held_out": {k: report["held_out"].get(k) for k in HELD_OUT_KEYS}, "onnx": str(onnx)})
    closed_loop = {}
    if args.trials > 0:
        nominals = [n.strip() for n in args.nominals.split(",") if n.strip()]
        filters = ["none", "teacher", *(f"onnx:{r['onnx']}" for r in rows)]
        results = evaluate(scene, nominals, filters, trials=args.trials, seed=args.seed, num_workers=args.workers, quiet=False)
        labels = {"none": "none", "teacher": "teacher", **{f"onnx:{r['onnx']}": f"f{r['fraction']:g}" for r in rows}}
        for label in labels.values():
            cells = [r for r in results if labels[r.filter] == label]
            closed_loop[label] = {
                "SR": sum(r.metrics["SR"] for r in cells) / len(cells),
                "CFR": sum(r.metrics["CFR"] for r in cells) / len(cells),
                "ci95": {k: list(pooled_interval((r.metrics[k], r.trials) for r in cells)) for k in ("SR", "CFR")},
                "per_nominal": {r.nominal: r.to_json() for r in cells},
            }
    summary = {"dataset": args.dataset, "scene": scene, "head": args.head, "model": model, "state_visits": None if args.epochs is not None else args.state_visits,
               "epochs": args.epochs, "trials": args.trials, "seed": args.seed,
               "rows": rows, "closed_loop": closed_loop, "wall_s": time.perf_counter() - start}
    out.mkdir(parents=True, exist_ok=True)
    (out / "data_size.json").write_text(json.dumps(summary, indent=1))
    table = ["| training states | epochs | logged P | logged R | logged MSE | boundary IoU | SR (%) | CFR (%) |", "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        cl = closed_loop.get(f"f{r['fraction']:g}")
        rates = [format_rate(cl[k], cl["ci95"][k]) if cl else "-" for k in ("SR", "CFR")]
        h = r["held_out"]
        table.append(f"| {r['train_states']} | {r['epochs']} | {h['logged_precision']:.3f} | {h['logged_recall']:.3f} | {h['logged_mse']:.4f} | {h['boundary_iou']:.3f} | {rates[0]} | {rates[1]} |")
    for label in ("none", "teacher"):
        if label in closed_loop:
            cl = closed_loop[label]
            table.append(f"| {label} | | | | | | {format_rate(cl['SR'], cl['ci95']['SR'])} | {format_rate(cl['CFR'], cl['ci95']['CFR'])} |")
    (out / "data_size.md").write_text("\n".join(table) + "\n")
    print(json.dumps(summary, indent=1))
    label = {r["fraction"]: f"f{r['fraction']:g}" for r in rows}
    line = ", ".join(f"{r['train_states']} states IoU {r['held_out']['boundary_iou']:.2f}"
                     + (f" CFR {100 * closed_loop[label[r['fraction']]]['CFR']:.0f}" if closed_loop else "") for r in rows)
    budget = f"{args.epochs} epochs each" if args.epochs is not None else f"~{args.state_visits} state visits each"
    print(f"data size in {scene} ({args.head}, {budget}, baseline the smallest share; {time.perf_counter() - start:.0f} s): {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

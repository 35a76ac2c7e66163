"""Train the RGB-only student safety filter on teacher-labelled datasets (``dcbf collect`` + ``dcbf augment``).

Held-out validation episodes are taken from every dataset (whole episodes, per nominal and
rollout type); after every epoch the weights are scored on a fixed subsample of the held-out states, the epoch of
the lowest selection score is kept, scored on every held-out state at the end, and training stops after --patience
epochs without a better score or at --epochs. OUT receives:

  student.pt   the deployable student (weights, model config, dataset hash, training report)
  best.pt, last.pt (with the optimiser state, rewritten mid-epoch too, for --resume), report.json,
  metrics.csv (the learning curves: `dcbf plot curves OUT`), tb/ (TensorBoard), config.json

  dcbf train runs/data/lobby --out runs/student/lobby --epochs 10
  dcbf train runs/data/lobby --out runs/student/lobby-il --sources il           # per-nominal ablation
  dcbf train runs/data/lobby --out runs/student/lobby-noaug --no-augment        # without augmentation
  dcbf train runs/data/lobby --out runs/student/lobby-nomargin --relabel beta=0   # margin ablation: beta = 0 labels
  dcbf train runs/data/lobby runs/data/lobby-dagger --out runs/student/lobby-r1 --init student:lobby   # a DAgger round
  dcbf train runs/data/lobby --out runs/student/lobby-ss --head safe-set       # the safe-set head
  dcbf train runs/data/lobby --out runs/student/lobby-drop --infeasible drop    # infeasible states discarded (published)
  torchrun --nproc_per_node 4 -m dcbf.cli train DATA --out OUT --device cuda   # multi-GPU (DDP)
"""

from __future__ import annotations

import argparse
import sys

HELP = "train the RGB-only student filter on datasets (held-out episodes, checkpoints, CSV/TensorBoard logs)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("datasets", nargs="+", metavar="DATASET", help="dataset folders (one camera and robot)")
    parser.add_argument("--out", required=True, help="run folder (student.pt, checkpoints, logs)")
    parser.add_argument("--epochs", type=int, default=10, help="most passes over the training episodes: the budget (default 10)")
    parser.add_argument("--patience", type=int, default=2, help="stop after this many epochs without a better held-out selection score (default 2; 0 = train every epoch)")
    parser.add_argument("--min-epochs", type=int, default=4, help="epochs trained before --patience may stop the run (default 4)")
    parser.add_argument("--val-subsample", type=int, default=4096, help="held-out states scored every epoch, a fixed seeded subsample; the best epoch is scored on all at the end (default 4096; 0 = all every epoch)")
    parser.add_argument("--full-every", type=int, default=0, metavar="K",
                        help="also score every held-out state after every K-th epoch, to check that the subsample chooses the full set's best epoch (default 0: only at the end)")
    parser.add_argument("--checkpoint-every", type=float, default=120.0, help="seconds between mid-epoch checkpoints (last.pt, resumable with --resume) (default 120)")
    parser.add_argument("--batch-states", type=int, default=64, help="states per batch, each with all its samples (default 64)")
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate, cosine-decayed to 10%% (default 1e-3)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the weights and batch order (default 0)")
    parser.add_argument("--split-seed", type=int, default=0, help="seed of the held-out episode split (default 0)")
    parser.add_argument("--val-fraction", type=float, default=0.15, help="share of each source's episodes held out (default 0.15)")
    parser.add_argument("--data-fraction", type=float, default=1.0, help="share of the training episodes used; held-out set unchanged (default 1)")
    parser.add_argument("--sources", default="", help="training episodes to keep: NOMINAL[:ROLLOUT],... e.g. il:nominal,expert (default all)")
    parser.add_argument("--no-augment", action="store_true", help="train on the logged u_nom only, not the augmented candidates")
    parser.add_argument("--vis-weight", type=float, default=0.05, help="weight of the visibility BCE in the loss (default 0.05)")
    parser.add_argument("--width", type=int, default=None, help="CNN channels (default 16)")
    parser.add_argument("--hidden", type=int, default=None, help="action-MLP width (default 128)")
    parser.add_argument("--grid-stride", type=int, choices=(4, 8), default=None, help="stride of the encoder's last grid, px: 8 (10 x 5 cells at 80 x 40 px, shipped) or 4 (20 x 10: keeps a person 6 m away, issue 37) (default 8)")
    parser.add_argument("--deadzone", type=float, default=None, help="deployed output drops corrections below this per axis (default 0 = off)")
    parser.add_argument("--rest-hold", type=float, default=None, help="deployed output at rest (< 0.05 m/s): an acceleration below this, m/s^2, brakes to rest instead (default 0 = off)")
    parser.add_argument("--head", choices=("mlp", "safe-set"), default=None, help="action head: mlp (published) or safe-set (half-planes + exact projection) (default mlp)")
    parser.add_argument("--half-planes", type=int, default=None, help="K, half-planes of the safe-set head (default 4)")
    parser.add_argument("--infeasible", choices=("fallback", "drop"), default="fallback", help="QP-infeasible states: train on the teacher's fallback (default) or drop them (published)")
    parser.add_argument("--fresh-candidates", type=int, default=7, help="new candidates per state every epoch, labelled by the batched QP (default 7; 0 = the stored augmented samples)")
    parser.add_argument("--logged-share", type=float, default=0.5, help="share of a state's weight on its logged command (default 0.5; 0 = every sample alike, published)")
    parser.add_argument("--decisive-weight", type=float, default=4.0, help="weight of decisive states: moving and braking hard or near an obstacle ahead, or steered hard by the teacher (default 4)")
    parser.add_argument("--rest-weight", type=float, default=0.25, help="weight of non-decisive states at rest (default 0.25)")
    parser.add_argument("--rest-run-steps", type=int, default=30, help="cap on one at-rest run's total weight, in states: a state of a longer run of L at-rest steps weighs this / L (default 30; 0 = no cap)")
    parser.add_argument("--no-edge-loss", action="store_true", help="fit the mlp head's raw output everywhere, also where the label lies on the action box's edge (ablation of the default, which fits the command that deploys there)")
    parser.add_argument("--set-weight", type=float, default=1.0, help="weight of the safe-set head's set loss (default 1; 0 = projection loss only)")
    parser.add_argument("--aux-weight", type=float, default=0.5, help="weight of the privileged auxiliary targets, ray log-ranges and the human (default 0.5; 0 = none)")
    parser.add_argument("--image-weight", type=float, default=0.0, help="weight of the image-space target, the human's image columns per frame (default 0 = none; needs schema-2 datasets)")
    parser.add_argument("--relabel", default="", help="relabel the data with teacher overrides FIELD=VALUE,... before training, e.g. beta=0 (the margin ablation)")
    parser.add_argument("--init", default="", help="start from this checkpoint's weights (path or student:SCENE; same architecture): fine-tuning, DAgger rounds")
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="training device (default cpu)")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--compile", action="store_true", help="train through torch.compile of the frame encoder (about a minute to compile; on CPU needs g++ or clang++)")
    parser.add_argument("--frame-cache-mb", type=float, default=8192.0, help="MiB of decoded frames kept in memory after the first read (whole datasets while they fit; default 8192; 0 = read the store every epoch)")
    parser.add_argument("--prefetch", type=int, default=2, help="batches made ahead on a background thread while the step trains (default 2; 0 = in line)")
    parser.add_argument("--max-minutes", type=float, default=None, help="wall-time budget, min: stop early when another epoch would overrun it, keeping the best epoch so far")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last.pt")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def run(args: argparse.Namespace) -> int:
    import json

    from student_edge.train import TrainConfig, train

    from teacher_drake.dataset.relabel import parse_overrides

    model = {
        k: v
        for k, v in (("width", args.width), ("hidden", args.hidden), ("grid_stride", args.grid_stride), ("deadzone", args.deadzone), ("rest_hold", args.rest_hold), ("head", args.head), ("half_planes", args.half_planes))
        if v is not None
    }
    try:
        relabel = parse_overrides(args.relabel)
        config = TrainConfig(
            epochs=args.epochs,
            patience=args.patience,
            min_epochs=args.min_epochs,
            val_subsample=args.val_subsample,
            full_every=args.full_every,
            checkpoint_s=args.checkpoint_every,
            batch_states=args.batch_states,
            lr=args.lr,
            vis_weight=args.vis_weight,
            val_fraction=args.val_fraction,
            split_seed=args.split_seed,
            data_fraction=args.data_fraction,
            sources=args.sources,
            augment=not args.no_augment,
            seed=args.seed,
            threads=args.threads,
            compile=args.compile,
            frame_cache_mb=args.frame_cache_mb,
            prefetch=args.prefetch,
            device=args.device,
            model=model,
            init=args.init,
            relabel=relabel,
            infeasible=args.infeasible,
            fresh_candidates=args.fresh_candidates,
            logged_share=args.logged_share,
            decisive_weight=args.decisive_weight,
            rest_weight=args.rest_weight,
            rest_run_steps=args.rest_run_steps,
            edge_loss=not args.no_edge_loss,
            set_weight=args.set_weight,
            aux_weight=args.aux_weight,
            image_weight=args.image_weight,
        )
        path = train(args.datasets, args.out, config, resume=args.resume, quiet=args.quiet, max_minutes=args.max_minutes)
    except ValueError as err:  # bad data, flags or run folder: DatasetError is a ValueError too
        print(f"dcbf train: error: {err}", file=sys.stderr)
        return 2
    if path.exists() and path.name == "student.pt":
        from student_edge.checkpoint import load_student

        _, meta = load_student(path)
        held = meta["report"]["held_out"]
        keys = ("loss", "precision", "recall", "action_error_intervened", "action_error_untouched", "logged_precision", "logged_recall", "logged_mse", "visibility_accuracy", "boundary_iou")
        print(json.dumps({k: held.get(k) for k in keys}))
        print(f"wrote {path}")
    return 0

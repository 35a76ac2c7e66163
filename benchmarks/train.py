"""Student training throughput on CPU, and the held-out metrics of every shipped student beside its baselines.

Throughput: training steps (forward, backward, Adam) of the default student at the default camera
size (40x80), batches of 64 states with K = 8 candidates each, on T torch threads:

- ``frame-sharing``: a batch of 64 states in runs of 16 consecutive control steps (history stride D = 3,
  as the built-in scenes record), each distinct frame encoded once (``StudentNet.encode_shared``): 22
  frames per run instead of 48 (what ``dcbf train`` does now, ``TrainConfig.run_states``);
- ``shared``: each state's three frames encoded once, the MLP applied to its K candidates (what
  ``dcbf train`` did before frame sharing: the "before" of the same run);
- baseline ``per-sample``: the frames encoded once per sample (K times per state), what a plain
  (frames, u, label) sample loader would do;
- ``compiled`` (``--compile``): frame-sharing with the encoder through ``torch.compile`` (dynamic shapes), what
  ``dcbf train --compile`` does; its one-off compilation (``compile_s``) is timed apart from the steps.

``--grid-stride 4`` times the finer-grid encoder (issue 37) instead of the default stride 8 (the step and the whole loop).

Whole loop (``--loop DATA``): ``dcbf train`` itself (targets, held-out pass, checkpoints) for E epochs on the dataset
DATA, with each head and the shipped recipe's targets (7 fresh candidates per state, the auxiliary heads), in a
subprocess per run: this tree against the named baseline commit (``--baseline``, default 270c075, before the frame
cache, the prefetching thread and the fused optimiser; its files from ``git archive``) and against this tree with the
frame cache and prefetching off (``in-line``), in the same run. Rate: training states x epochs / the loop's wall time
(held-out passes included); the held-out pass's time per epoch is the wall time left after the epochs' training time.

Held-out table: for each ``student_edge/pretrained/{scene}.pt`` whose dataset folder exists
(``--data DIR/{scene}``), the student, the pass-through filter (the baseline any filter must beat)
and the teacher relabelling the same held-out states (its own labels: the reference).

    python benchmarks/train.py                       # 2 threads, 20 steps; table from runs/data
    python benchmarks/train.py --threads 1 --steps 10 --no-table
    python benchmarks/train.py --no-table --loop runs/data/lobby --loop-epochs 2 --val-subsample 4096
    python benchmarks/train.py --no-table --compile --grid-stride 4   # eager against compiled, the stride-4 encoder
    python benchmarks/train.py --no-table --steps 5 --loop DATA --loop-runs now,ddp --loop-heads mlp --loop-data-fraction 0.3
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def throughput(threads: int, steps: int, batch: int = 64, k: int = 8, seed: int = 0, device: str = "cpu", run: int = 16, stride: int = 3,
               grid_stride: int = 8, compiled: bool = False) -> dict:
    """states/s and samples/s of the frame-sharing step, the per-state encoding step and the per-sample baseline (and
    of the frame-sharing step through a compiled encoder, with ``compiled``)."""
    import torch

    from student_edge.model import StudentConfig, StudentNet
    from student_edge.train import loss_of

    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    cfg = StudentConfig(grid_stride=grid_stride)
    frames = torch.randint(0, 256, (batch, 3, cfg.image_height, cfg.image_width, 3), dtype=torch.uint8, device=device)
    speed = torch.rand(batch, 1, device=device) * 0.8 + 0.1
    u = torch.rand(batch * k, 2, device=device) * 2 - 1
    target = torch.rand(batch * k, 2, device=device) * 2 - 1
    visible = (torch.rand(batch, device=device) > 0.5).float()
    state = torch.arange(batch, device=device).repeat_interleave(k)
    # frame rows of runs of `run` consecutive states (t-2D, t-D, t), runs far apart
    t = torch.arange(batch, device=device)
    now = (t // run) * 10_000 + t % run + 2 * stride
    keys = torch.stack([now - 2 * stride, now - stride, now], dim=1)
    out = {}
    for mode in ("frame-sharing", "shared", "per-sample", *(["compiled"] if compiled else [])):
        net = StudentNet(cfg).to(device)
        opt = torch.optim.Adam(net.parameters(), 1e-3)
        encoder = torch.compile(net.encoder, dynamic=True) if mode == "compiled" else None

        def step():
            if mode in ("frame-sharing", "compiled"):
                feats = net.encode_shared(frames, keys, encoder=encoder)
                pred = net.act(feats[state], speed[state], u, clip=False)
                logits = net.visibility_logit(feats)
            elif mode == "shared":
                feats = net.encode(frames)
                pred = net.act(feats[state], speed[state], u, clip=False)
                logits = net.visibility_logit(feats)
            else:
                feats = net.encode(frames[state])
                pred = net.act(feats, speed[state], u, clip=False)
                logits = net.visibility_logit(feats[::k])
            loss, _, _ = loss_of(pred, target, logits, visible, 0.05)
            opt.zero_grad()
            loss.backward()
            opt.step()

        start = time.perf_counter()
        step()  # warm-up (and the compilation)
        warm_s = time.perf_counter() - start
        start = time.perf_counter()
        for _ in range(steps):
            step()
        if device != "cpu":
            torch.cuda.synchronize()
        dt = (time.perf_counter() - start) / steps
        out[mode] = {"states_per_s": batch / dt, "samples_per_s": batch * k / dt, **({"compile_s": warm_s} if mode == "compiled" else {})}
    return out


_LOOP = """
import json, sys, time
from student_edge.train import TrainConfig, train
data, out, head, epochs, threads, extra = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]), json.loads(sys.argv[6])
started = time.perf_counter()
model = {"head": head, **extra.pop("model", {})}
train([data], out, TrainConfig(epochs=epochs, threads=threads, model=model, **extra), quiet=True)
print(json.dumps({"process_s": time.perf_counter() - started}))
"""


def whole_loop(data: str, tree: Path, head: str, epochs: int, threads: int, extra: dict, ranks: int = 1) -> dict:
    """Train ``head`` on ``data`` for ``epochs`` with the code in ``tree`` (a subprocess; ``ranks`` > 1: that many
    processes under ``torchrun``, DDP over gloo, ``threads`` each); the loop's rates from rank 0's report."""
    import os
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        script = Path(tmp) / "loop.py"
        script.write_text(_LOOP)
        launcher = [sys.executable] if ranks == 1 else [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={ranks}"]
        done = subprocess.run([*launcher, str(script), str(Path(data).resolve()), str(out), head, str(epochs), str(threads), json.dumps(extra)],
                              env={**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": str(threads)}, capture_output=True, text=True, cwd=tmp)
        if done.returncode:
            raise RuntimeError(f"whole-loop run ({head}, {ranks} process(es)) failed:\n{done.stderr[-4000:]}")
        report = json.loads((out / "report.json").read_text())
    trained = report["train_states"] * report["epochs_done"]
    train_s = report["epochs_done"] * report["train_states"] / report["states_per_s"]
    process_s = [json.loads(line)["process_s"] for line in done.stdout.splitlines() if line.startswith('{"process_s"')]
    return {"loop_states_per_s": trained / report["wall_s"], "train_states_per_s": report["states_per_s"], "train_states": report["train_states"],
            "val_states": report["val_states"], "epochs": report["epochs_done"], "wall_s": report["wall_s"], "ranks": ranks, "threads": threads,
            "batch_states": extra.get("batch_states", 64),
            "held_out_s_per_epoch": (report["wall_s"] - train_s) / report["epochs_done"], "process_s": max(process_s),
            "best_epoch": report.get("best_epoch"), "final_logged_mse": (report.get("held_out") or {}).get("logged_mse")}


LOOP_RUNS = ("baseline", "now", "in-line", "compiled", "ddp")
"""The whole-loop runs ``--loop-runs`` picks from."""


def loop_section(data: str, baseline: str, epochs: int, threads: int, val_subsample: int, grid_stride: int = 8,
                 runs: tuple[str, ...] = ("baseline", "now", "in-line"), heads: tuple[str, ...] = ("mlp", "safe-set"),
                 ranks: int = 2, data_fraction: float = 1.0) -> dict:
    """{head: {run: ...}} of ``whole_loop`` with the shipped recipe's targets (7 fresh candidates, the auxiliary heads
    at 0.5), for the ``runs`` named: 'baseline', the files of ``git archive baseline`` (it must know those fields:
    270c075 or later); 'now', this tree; 'in-line', this tree without the frame cache and prefetching; 'compiled', with
    ``TrainConfig.compile``; 'ddp', this tree in ``ranks`` one-thread processes under torchrun, each on 64 / ranks
    states per batch, so the global batch is the recipe's 64 (against 'now' on ``threads`` threads in one process)."""
    import subprocess
    import tempfile

    root = Path(__file__).resolve().parent.parent
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        if "baseline" in runs:
            archive = subprocess.run(["git", "-C", str(root), "archive", baseline], capture_output=True, check=True).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        for head in heads:
            now = {"patience": 0, "val_subsample": val_subsample, "fresh_candidates": 7, "aux_weight": 0.5, "model": {"grid_stride": grid_stride},
                   **({"data_fraction": data_fraction} if data_fraction < 1.0 else {})}
            plan = {"baseline": (Path(tmp), now, threads, 1), "now": (root, now, threads, 1),
                    "in-line": (root, {**now, "prefetch": 0, "frame_cache_mb": 0.0}, threads, 1),
                    "compiled": (root, {**now, "compile": True}, threads, 1),
                    "ddp": (root, {**now, "batch_states": 64 // ranks}, 1, ranks)}
            out[head] = {name: whole_loop(data, tree, head, epochs, t, dict(extra), r) for name, (tree, extra, t, r) in plan.items() if name in runs}
    return out


def held_out_table(data_root: Path, boundary_states: int) -> dict:
    """{scene: [student, passthrough, teacher] metric rows} for each shipped student with its dataset present."""
    from student_edge.checkpoint import PRETRAINED_DIR
    from student_edge.report import held_out_report

    table = {}
    for ckpt in sorted(PRETRAINED_DIR.glob("*.pt")):
        folder = data_root / ckpt.stem
        if (folder / "dataset.json").is_file():
            table[ckpt.stem] = held_out_report(str(ckpt), str(folder), boundary_states=boundary_states)
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--steps", type=int, default=20, help="timed training steps per mode (default 20)")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--data", default="runs/data", help="folder holding {scene}/ datasets for the held-out table")
    parser.add_argument("--boundary-states", type=int, default=128, help="held-out states on the boundary grid")
    parser.add_argument("--no-table", action="store_true", help="throughput only")
    parser.add_argument("--loop", default=None, metavar="DATA", help="also time the whole dcbf train loop on this dataset, both heads, against --baseline")
    parser.add_argument("--loop-epochs", type=int, default=2, help="epochs of each whole-loop run (default 2)")
    parser.add_argument("--loop-runs", default="baseline,now,in-line", help=f"whole-loop runs, comma-separated, of {','.join(LOOP_RUNS)} (default baseline,now,in-line)")
    parser.add_argument("--loop-heads", default="mlp,safe-set", help="whole-loop heads, comma-separated (default mlp,safe-set)")
    parser.add_argument("--ranks", type=int, default=2, help="processes of the 'ddp' whole-loop run (default 2)")
    parser.add_argument("--loop-data-fraction", type=float, default=1.0, help="share of the training episodes the whole-loop runs keep (TrainConfig.data_fraction)")
    parser.add_argument("--val-subsample", type=int, default=4096, help="this tree's per-epoch held-out subsample in the whole-loop runs (default 4096)")
    parser.add_argument("--compile", action="store_true", help="also time the step (and the whole loop) through torch.compile of the encoder")
    parser.add_argument("--grid-stride", type=int, choices=(4, 8), default=8, help="the encoder's last-grid stride in the step timings and the whole loop (default 8)")
    parser.add_argument("--baseline", default="270c075", help="commit whose dcbf train is the whole loop's baseline (default 270c075, before the frame cache and prefetching)")
    args = parser.parse_args(argv)

    result = {"threads": args.threads, "device": args.device, "grid_stride": args.grid_stride,
              "throughput": throughput(args.threads, args.steps, device=args.device, grid_stride=args.grid_stride, compiled=args.compile)}
    if args.loop:
        runs = tuple(r for r in args.loop_runs.split(",") if r) + (("compiled",) if args.compile and "compiled" not in args.loop_runs else ())
        if set(runs) - set(LOOP_RUNS):
            parser.error(f"--loop-runs: unknown {sorted(set(runs) - set(LOOP_RUNS))}; choose from {LOOP_RUNS}")
        result["loop"] = loop_section(args.loop, args.baseline, args.loop_epochs, args.threads, args.val_subsample, args.grid_stride, runs,
                                      tuple(h for h in args.loop_heads.split(",") if h), args.ranks, args.loop_data_fraction)
    if not args.no_table:
        result["held_out"] = held_out_table(Path(args.data), args.boundary_states)
    print(json.dumps(result, indent=2))
    t = result["throughput"]
    summary = (
        f"student training (grid stride {args.grid_stride}) on {args.device} x{args.threads} threads: frame-sharing batches {t['frame-sharing']['states_per_s']:.0f} states/s "
        f"({t['frame-sharing']['samples_per_s']:.0f} samples/s, K=8, runs of 16) vs per-state encoding (before) {t['shared']['states_per_s']:.0f} states/s "
        f"({t['frame-sharing']['states_per_s'] / t['shared']['states_per_s']:.2f}x) vs per-sample encoding {t['per-sample']['states_per_s']:.0f} states/s"
    )
    if "compiled" in t:
        summary += (f"; compiled encoder {t['compiled']['states_per_s']:.0f} states/s ({t['compiled']['states_per_s'] / t['frame-sharing']['states_per_s']:.2f}x "
                    f"frame-sharing, compiled in {t['compiled']['compile_s']:.0f} s)")
    for head, runs in result.get("loop", {}).items():
        summary += f"; whole loop {head}: " + ", ".join(f"{name} {r['loop_states_per_s']:.0f} states/s (held-out {r['held_out_s_per_epoch']:.1f} s/epoch)" for name, r in runs.items())
        if "now" in runs:
            summary += "; against now: " + ", ".join(f"{name} x{r['loop_states_per_s'] / runs['now']['loop_states_per_s']:.2f}" for name, r in runs.items() if name != "now")
    for scene, rows in result.get("held_out", {}).items():
        by = {r["filter"]: r for r in rows}
        summary += f"; {scene}: IoU {by['student'].get('boundary_iou', 0):.2f} (pass-through {by['passthrough'].get('boundary_iou', 0):.2f})"
    print(summary)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

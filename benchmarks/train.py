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


def whole_loop(data: str, tree: Path, head: str, epochs: int, threads: int, extra: dict) -> dict:
    """Train ``head`` on ``data`` for ``epochs`` with the code in ``tree`` (a subprocess); the loop's rates from its report."""
    import os
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        done = subprocess.run([sys.executable, "-c", _LOOP, data, str(out), head, str(epochs), str(threads), json.dumps(extra)],
                              env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True, text=True, check=True, cwd=tmp)
        report = json.loads((out / "report.json").read_text())
    trained = report["train_states"] * report["epochs_done"]
    train_s = report["epochs_done"] * report["train_states"] / report["states_per_s"]
    return {"loop_states_per_s": trained / report["wall_s"], "train_states_per_s": report["states_per_s"], "train_states": report["train_states"],
            "val_states": report["val_states"], "epochs": report["epochs_done"], "wall_s": report["wall_s"],
            "held_out_s_per_epoch": (report["wall_s"] - train_s) / report["epochs_done"], "process_s": json.loads(done.stdout.splitlines()[-1])["process_s"]}


def loop_section(data: str, baseline: str, epochs: int, threads: int, val_subsample: int, compiled: bool = False, grid_stride: int = 8) -> dict:
    """{head: {'baseline': ..., 'now': ..., 'in-line': ..., 'compiled': ...}} of ``whole_loop`` with the shipped recipe's
    targets (7 fresh candidates, the auxiliary heads at 0.5), the baseline's files from ``git archive baseline`` (it must
    know those fields: 270c075 or later), 'in-line': this tree without the frame cache and prefetching, 'compiled': this
    tree with ``TrainConfig.compile`` (with ``compiled``)."""
    import subprocess
    import tempfile

    root = Path(__file__).resolve().parent.parent
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(root), "archive", baseline], capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        for head in ("mlp", "safe-set"):
            now = {"patience": 0, "val_subsample": val_subsample, "fresh_candidates": 7, "aux_weight": 0.5, "model": {"grid_stride": grid_stride}}
            out[head] = {"baseline": whole_loop(data, Path(tmp), head, epochs, threads, now), "now": whole_loop(data, root, head, epochs, threads, now),
                         "in-line": whole_loop(data, root, head, epochs, threads, {**now, "prefetch": 0, "frame_cache_mb": 0.0})}
            if compiled:
                out[head]["compiled"] = whole_loop(data, root, head, epochs, threads, {**now, "compile": True})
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
    parser.add_argument("--val-subsample", type=int, default=4096, help="this tree's per-epoch held-out subsample in the whole-loop runs (default 4096)")
    parser.add_argument("--compile", action="store_true", help="also time the step (and the whole loop) through torch.compile of the encoder")
    parser.add_argument("--grid-stride", type=int, choices=(4, 8), default=8, help="the encoder's last-grid stride in the step timings and the whole loop (default 8)")
    parser.add_argument("--baseline", default="270c075", help="commit whose dcbf train is the whole loop's baseline (default 270c075, before the frame cache and prefetching)")
    args = parser.parse_args(argv)

    result = {"threads": args.threads, "device": args.device, "grid_stride": args.grid_stride,
              "throughput": throughput(args.threads, args.steps, device=args.device, grid_stride=args.grid_stride, compiled=args.compile)}
    if args.loop:
        result["loop"] = loop_section(args.loop, args.baseline, args.loop_epochs, args.threads, args.val_subsample, args.compile, args.grid_stride)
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
        b, n = runs["baseline"], runs["now"]
        summary += (f"; whole loop {head}: {n['loop_states_per_s']:.0f} states/s (held-out pass {n['held_out_s_per_epoch']:.1f} s/epoch) vs baseline "
                    f"{args.baseline} {b['loop_states_per_s']:.0f} ({b['held_out_s_per_epoch']:.1f} s/epoch), x{n['loop_states_per_s'] / b['loop_states_per_s']:.2f}; "
                    f"in line (no frame cache, no prefetch) {runs['in-line']['loop_states_per_s']:.0f}")
        if "compiled" in runs:
            summary += f", compiled {runs['compiled']['loop_states_per_s']:.0f} states/s (x{runs['compiled']['loop_states_per_s'] / n['loop_states_per_s']:.2f} this tree eager)"
    for scene, rows in result.get("held_out", {}).items():
        by = {r["filter"]: r for r in rows}
        summary += f"; {scene}: IoU {by['student'].get('boundary_iou', 0):.2f} (pass-through {by['passthrough'].get('boundary_iou', 0):.2f})"
    print(summary)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

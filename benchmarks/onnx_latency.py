"""Latency of the exported student filter on one CPU thread: SafetyFilter.step and the bare InferenceSession,
fp32 / fp16 / int8, against PyTorch eager (fp32) on the same inputs in the same run.

Exports the student (``--checkpoint``; default the shipped ``student:lobby``, or while none is shipped
the untrained default architecture at the default 80x40 camera size: weights do not change the latency,
but the untrained student is the pass-through filter, so its variants' errors say nothing) with ``export.writer.export_student``, writes
the fp16 and int8 variants (int8 calibrated on ``--dataset`` states, or on seeded random states when no
dataset is given: the latency is the same, the accuracy figure is then for random inputs), and times,
pinned to one core with one onnxruntime / torch thread:

- ``step``: ``student_edge.runtime.SafetyFilter.step`` fed camera frames at the model size
  (time-based history with stamps jittered by up to 5 ms, the stale-pixel check, input copies,
  clipping included);
- ``step_resize``: the same with 4x larger camera frames (320x160), so the resize is included;
- ``step_camera_4_3``: 640x480 frames (a 4:3 webcam), centre-cropped to 640x320 and resized;
- ``step_camera_hfov``: 1280x720 frames at 120 deg (a ZED 2 at 16:9, ``camera_hfov_deg=120``),
  cropped to the model's 110 deg by pinhole geometry and resized;
- ``session``: ``InferenceSession.run`` on a ready (1, 3, 40, 80, 3) batch: the named baseline
  every ``step`` figure is compared against (``step_overhead_ms``: step p50 - session p50);
- baseline ``torch_eager``: ``StudentNet.forward`` under ``torch.inference_mode`` on the same batch.

The fp16 and int8 files are written with ``export.quantise`` directly (``dcbf export`` would not
write a variant beyond ``VARIANT_ATOL``), and their error against fp32 is reported with whether
``dcbf export`` would ship them.

Budget: the published filter takes 9.2 ms on a Jetson Orin NX; target here p50 of ``step`` <= 1 ms at
80x40 and a file under 4 MB. ``--providers CUDAExecutionProvider`` times the same on a GPU (needs an
onnxruntime build with CUDA).

Both heads by default (``--head``): the published mlp and the safe-set head (``StudentConfig.head``), whose
graph adds the exact projection onto its K half-planes.

    python benchmarks/onnx_latency.py [--checkpoint CKPT] [--dataset DIR] [--random-weights] [--head both] [--calls 2000] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

PUBLISHED_JETSON_MS = 9.2
TARGET_STEP_P50_MS = 1.0
TARGET_FILE_BYTES = 4_000_000
DEFAULT_SCENE = "lobby"
"""The shipped student timed by default (the untrained default architecture while none is shipped)."""


def percentiles(samples_s: list[float]) -> dict[str, float]:
    ms = 1e3 * np.asarray(samples_s)
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)), "mean_ms": float(ms.mean()), "calls": len(ms)}


def time_calls(fn, calls: int, warmup: int) -> dict[str, float]:
    for i in range(warmup):
        fn(i)
    samples = []
    for i in range(calls):
        t0 = time.perf_counter()
        fn(i)
        samples.append(time.perf_counter() - t0)
    return percentiles(samples)


def time_filter(path: Path, camera_frames: np.ndarray, providers, calls: int, warmup: int, camera_hfov_deg: float | None = None) -> dict[str, float]:
    from student_edge.runtime import FailSafeWarning, SafetyFilter

    filt = SafetyFilter(path, providers, threads=1, camera_hfov_deg=camera_hfov_deg)
    period = filt.spec.control_period_s
    n = len(camera_frames)
    jitter = np.random.default_rng(0).uniform(-0.005, 0.005, 997)
    count = [0]

    def step(_i: int) -> None:
        k = count[0] = count[0] + 1
        filt.step(camera_frames[k % n], 0.5, (0.3, 0.1), stamp_s=k * period + jitter[k % 997])

    with warnings.catch_warnings():
        warnings.simplefilter("error", FailSafeWarning)  # a fail-safe would time the wrong path
        return time_calls(step, calls, warmup)


def random_weight_checkpoint(path: Path, seed: int = 0, head: str = "mlp") -> Path:
    """A default-architecture student with ``head`` and every weight drawn at random (fan-in scaled), saved as a checkpoint."""
    import torch

    from student_edge.checkpoint import default_meta, save_checkpoint
    from student_edge.model import StudentConfig, StudentNet

    net = StudentNet(StudentConfig(head=head))
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in net.parameters():
            fan_in = p[0].numel() if p.ndim > 1 else 4
            p.copy_(torch.randn(p.shape, generator=gen) * (1.0 / fan_in) ** 0.5)
        (net.mlp if head == "mlp" else net.set_head)[-1].weight.mul_(0.3)
    meta = {k: v for k, v in default_meta(net.config).items() if k not in ("model_config", "package_version", "report")}
    return save_checkpoint(path, net.eval(), model_config=net.config, dataset_meta=meta)


def measure(checkpoint: str | None, folder: Path, dataset: str | None, providers, calls: int, warmup: int) -> tuple[dict, dict]:
    """Export ``checkpoint`` (None: the untrained default student) and its fp16 / int8 variants into ``folder`` and time
    every file and PyTorch eager; returns (per-file results, PyTorch eager timing)."""
    import onnxruntime as ort
    import torch

    from export import quantise
    from export.check import check_student_onnx, dataset_inputs, random_inputs
    from export.writer import CALIBRATION_SAMPLES, VARIANT_ATOL, export_student, variant_path
    from student_edge.checkpoint import load_student
    from student_edge.model import default_student

    folder.mkdir(parents=True, exist_ok=True)
    fp32 = folder / "filter.onnx"
    reports = {"fp32": export_student(checkpoint, fp32, untrained=checkpoint is None, dataset=dataset).reports["fp32"]}
    spec = reports["fp32"].spec
    calibration_states = dataset_inputs(dataset, spec, CALIBRATION_SAMPLES, 1)[0] if dataset else random_inputs(spec, CALIBRATION_SAMPLES, seed=1)
    quantise.write_fp16(fp32, variant_path(fp32, "fp16"))
    quantise.write_int8(fp32, variant_path(fp32, "int8"), calibration_states)
    held_on = "dataset" if dataset else "random"
    ships = {}
    for name in ("fp16", "int8"):
        reports[name] = check_student_onnx(variant_path(fp32, name), reference=fp32, dataset=dataset, atol=float("inf"))
        ships[name] = reports[name].max_abs_err[held_on] <= VARIANT_ATOL[name]
    net = load_student(checkpoint)[0] if checkpoint else default_student(0)

    rng = np.random.default_rng(0)
    h, w = spec.image_height, spec.image_width
    frames_model = rng.integers(0, 256, (16, h, w, 3), dtype=np.uint8)
    frames_camera = rng.integers(0, 256, (16, 4 * h, 4 * w, 3), dtype=np.uint8)
    frames_4_3 = rng.integers(0, 256, (8, 480, 640, 3), dtype=np.uint8)
    frames_zed = rng.integers(0, 256, (4, 720, 1280, 3), dtype=np.uint8)
    batch = {"frames": frames_model[None, :3].copy(), "speed": np.float32([[0.5]]), "u_nom": np.float32([[0.3, 0.1]])}

    results: dict[str, dict] = {}
    for name in ("fp32", "fp16", "int8"):
        path = reports[name].path
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        session = ort.InferenceSession(str(path), options, providers=providers or ["CPUExecutionProvider"])
        results[name] = {
            "file_bytes": path.stat().st_size,
            "max_abs_err_vs": reports[name].against,
            "max_abs_err": reports[name].max_abs_err,
            "dcbf_export_ships_it": ships.get(name, True),
            "session": time_calls(lambda i, s=session: s.run(["u_safe"], batch), calls, warmup),
            "step": time_filter(path, frames_model, providers, calls, warmup),
            "step_resize": time_filter(path, frames_camera, providers, calls, warmup),
            "step_camera_4_3": time_filter(path, frames_4_3, providers, calls, warmup),
            "step_camera_hfov": time_filter(path, frames_zed, providers, calls, warmup, camera_hfov_deg=120.0),
        }
        base = results[name]["session"]["p50_ms"]
        results[name]["step_overhead_ms"] = {k: results[name][k]["p50_ms"] - base for k in ("step", "step_resize", "step_camera_4_3", "step_camera_hfov")}
    torch_batch = [torch.from_numpy(batch[k]) for k in ("frames", "speed", "u_nom")]
    with torch.inference_mode():
        torch_eager = time_calls(lambda i: net(*torch_batch), calls, warmup)
    return {"trained": spec.trained, "image": f"{w}x{h}", "held_on": held_on, "files": results}, torch_eager


def _variant(m: dict, name: str) -> str:
    r = m["files"][name]
    err = r["max_abs_err"][m["held_on"]]
    return f"{name} step {r['step']['p50_ms']:.3f} ms (max err {err:.2g} on {m['held_on']} states{'' if r['dcbf_export_ships_it'] else ', not shipped'})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default=None, help="student checkpoint or student:SCENE (default: untrained default architecture)")
    parser.add_argument("--dataset", default=None, help="dataset folder for the int8 calibration and the accuracy figures")
    parser.add_argument("--random-weights", action="store_true", help="time students with every weight random (so the fp16/int8 errors mean something before a trained one exists)")
    parser.add_argument("--head", choices=("mlp", "safe-set", "both"), default="both", help="with --random-weights or no checkpoint: which head(s) to time (default both)")
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--quick", action="store_true", help="300 calls per measurement")
    parser.add_argument("--providers", default=None, help="onnxruntime execution providers, comma-separated (default CPU)")
    parser.add_argument("--out", default=None, help="keep the exported files in this folder (default: a temporary one)")
    args = parser.parse_args()
    calls = 300 if args.quick else args.calls
    warmup = max(50, calls // 10)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import logging

    import onnxruntime as ort
    import torch

    for noisy in ("torch.onnx", "onnx_ir", "onnxscript"):
        logging.getLogger(noisy).setLevel(logging.ERROR)
    torch.set_num_threads(1)
    from student_edge.checkpoint import PRETRAINED_DIR, default_meta, save_checkpoint
    from student_edge.model import StudentConfig, default_student

    scratch = None if args.out else tempfile.TemporaryDirectory(prefix="dcbf-onnx-latency-")
    folder = Path(args.out) if args.out else Path(scratch.name)
    heads = ("mlp", "safe-set") if args.head == "both" else (args.head,)
    models: dict[str, tuple[str | None, str]] = {}
    if args.checkpoint:
        models["checkpoint"] = (args.checkpoint, args.checkpoint)
    elif args.random_weights:
        for head in heads:
            models[head] = (str(random_weight_checkpoint(folder / f"random-{head}.pt", head=head)), f"default architecture, {head} head, every weight random (seed 0)")
    else:
        for head in heads:
            if head == "mlp" and (PRETRAINED_DIR / f"{DEFAULT_SCENE}.pt").is_file():
                models[head] = (f"student:{DEFAULT_SCENE}", f"student:{DEFAULT_SCENE}")
            elif head == "mlp":
                models[head] = (None, "untrained default_student(0) (pass-through: variant errors are ~0)")
            else:  # the untrained safe-set student (pass-through; the projection's candidates are all computed anyway)
                net = default_student(0, StudentConfig(head=head))
                meta = {k: v for k, v in default_meta(net.config).items() if k not in ("model_config", "package_version", "report")}
                path = save_checkpoint(folder / f"untrained-{head}.pt", net, model_config=net.config, dataset_meta=meta)
                models[head] = (str(path), f"untrained default architecture, {head} head (pass-through)")
    providers = [p.strip() for p in args.providers.split(",")] if args.providers else None
    per_model = {}
    for key, (checkpoint, label) in models.items():
        result, eager = measure(checkpoint, folder / key, args.dataset, providers, calls, warmup)
        per_model[key] = {"model": label, **result, "torch_eager_fp32": eager}
    summary = {
        "threads": 1,
        "providers": providers or ["CPUExecutionProvider"],
        "int8_calibration": "dataset" if args.dataset else "random states (no --dataset)",
        "models": per_model,
        "baseline": "PyTorch eager fp32 of the same student, same inputs, same run",
        "targets": {"step_p50_ms": TARGET_STEP_P50_MS, "file_bytes": TARGET_FILE_BYTES, "published_jetson_orin_nx_ms": PUBLISHED_JETSON_MS},
        "onnxruntime": ort.__version__,
        "torch": torch.__version__,
    }
    if scratch is not None:
        scratch.cleanup()
    print(json.dumps(summary, indent=2))
    for key, m in per_model.items():
        r = m["files"]["fp32"]
        print(
            f"onnx_latency[{key}, {m['image']}, 1 thread]: SafetyFilter.step fp32 p50 {r['step']['p50_ms']:.3f} ms (p99 {r['step']['p99_ms']:.3f}; "
            f"with 4x resize {r['step_resize']['p50_ms']:.3f}; 640x480 crop {r['step_camera_4_3']['p50_ms']:.3f}; "
            f"1280x720 at 120 deg crop {r['step_camera_hfov']['p50_ms']:.3f}), baseline bare session {r['session']['p50_ms']:.3f} ms "
            f"(step overhead {r['step_overhead_ms']['step']:+.3f} ms); {_variant(m, 'fp16')}, {_variant(m, 'int8')}; "
            f"baseline PyTorch eager {m['torch_eager_fp32']['p50_ms']:.3f} ms; file {r['file_bytes'] / 1e6:.2f} MB "
            f"(targets: step p50 <= {TARGET_STEP_P50_MS} ms, < 4 MB; published Jetson Orin NX {PUBLISHED_JETSON_MS} ms)"
        )

if __name__ == "__main__":
    main()

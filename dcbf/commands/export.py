"""Export a student filter to one self-describing ONNX file for the robot, checked before it is kept.

  dcbf export runs/student/lobby/student.pt --out filter.onnx
  dcbf export student:lobby --out filter.onnx --dataset runs/data/lobby --variants fp16,int8
  dcbf export --untrained --out filter.onnx        # random weights: check latency and integration first

The file has inputs frames uint8 [B, 3, H, W, 3] (t-2D, t-D, t; RGB as the camera gives it),
speed float32 [B, 1] (m/s) and u_nom float32 [B, 2] (a m/s^2, omega rad/s), output u_safe
float32 [B, 2], and metadata with the image size, history stride, control period, action
box, field of view, dataset config hash and versions. Every written file passes
export.check_student_onnx (onnxruntime matches PyTorch to 1e-4 on random states and, with
--dataset, on dataset states); a file that fails is deleted. Variants go beside the file
(filter.fp16.onnx, filter.int8.onnx) and are checked against it; int8 is calibrated on
--dataset states. A variant further from the fp32 file than 0.005 (fp16) or 0.02 (int8) on
dataset states is not written, and the reason is printed. Run it with `python -m student_edge.run --model filter.onnx --video in.mp4`.
"""

from __future__ import annotations

import argparse
import json
import sys

HELP = "export a student filter to one checked ONNX file (plus fp16/int8 variants)"


def _variants(text: str) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", nargs="?", default=None, help="student checkpoint file, or student:SCENE for a shipped student")
    parser.add_argument("--out", required=True, help="the ONNX file to write")
    parser.add_argument("--untrained", action="store_true", help="export a randomly initialised student of the default architecture and camera size (marked untrained)")
    parser.add_argument("--dataset", default=None, help="dataset folder: real states for the parity check and the int8 calibration")
    parser.add_argument("--variants", type=_variants, default=[], help="comma-separated: fp16, int8 (int8 needs --dataset)")
    parser.add_argument("--seed", type=int, default=0, help="weight seed of --untrained, seed of the check's random states (default 0)")
    parser.add_argument("--json", default=None, help="also write the check reports here (JSON)")
    parser.add_argument("--quiet", action="store_true", help="no log output")


def run(args: argparse.Namespace) -> int:
    from export.writer import export_student

    if args.untrained == (args.checkpoint is not None):
        print("dcbf export: error: give exactly one of a checkpoint (path or student:SCENE) and --untrained", file=sys.stderr)
        return 2
    try:
        result = export_student(args.checkpoint, args.out, untrained=args.untrained, seed=args.seed, dataset=args.dataset, variants=args.variants)
    except ValueError as err:  # OnnxCheckError, a bad checkpoint, dataset or variant
        print(f"dcbf export: error: {err}", file=sys.stderr)
        return 2
    for name, report in result.reports.items():
        errs = ", ".join(f"{k} {v:.2g}" for k, v in report.max_abs_err.items())
        against = "PyTorch" if report.against == "pytorch" else "the fp32 file"
        print(f"{name}: {report.path} ({report.size_bytes / 1e6:.2f} MB, trained={report.spec.trained}); max |onnxruntime - {against}|: {errs} (tolerance {report.atol:g})")
    for reason in result.skipped.values():
        print(reason)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result.to_dict(), f, indent=2)
        print(f"wrote {args.json}")
    return 0

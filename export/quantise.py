"""fp16 and static int8 variants of an fp32 filter file (onnxruntime's converters), with the same inputs, outputs and metadata.

- fp16: every float initializer and activation in half precision (``onnxruntime.transformers.float16``),
  inputs and outputs kept (uint8 frames, float32 speed, u_nom and u_safe), casts at the edges.
- int8: static QDQ quantisation (``onnxruntime.quantization.quantize_static``) of the convolutions and
  linear layers (``QUANTISED_OPS``), weights per channel, activations calibrated (min-max) on dataset states, after onnxruntime's quantisation pre-processing
  (shape inference, graph optimisation).

Both copy the fp32 file's metadata and set ``precision``. ``export.writer.export_student`` checks each
against the fp32 file and reports the error it meets.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import onnx

from student_edge.runtime import INPUT_NAMES

QUANTISED_OPS = ("Conv", "Gemm", "MatMul")
"""Ops run in int8; the preprocessing, the residual on u_nom and the clip to the action box stay in float,
so a command is never moved off the box by a quantisation step."""


def _copy_metadata(src: onnx.ModelProto, dst: onnx.ModelProto, precision: str) -> None:
    props = {p.key: p.value for p in src.metadata_props}
    props["precision"] = precision
    del dst.metadata_props[:]
    for key, value in props.items():
        entry = dst.metadata_props.add()
        entry.key, entry.value = key, value


def _sort_nodes(graph: onnx.GraphProto) -> None:
    """Put ``graph.node`` in topological order (the fp16 converter appends its input casts at the end, which onnx.checker rejects)."""
    known = {i.name for i in graph.input} | {t.name for t in graph.initializer} | {""}
    pending, ordered = list(graph.node), []
    while pending:
        ready = [n for n in pending if all(x in known for x in n.input)]
        if not ready:
            raise ValueError(f"graph has a cycle or a dangling input among nodes {[n.name for n in pending][:5]}")
        for n in ready:
            known.update(n.output)
        ordered += ready
        taken = {id(n) for n in ready}
        pending = [n for n in pending if id(n) not in taken]
    del graph.node[:]
    graph.node.extend(ordered)


def write_fp16(src: str | Path, out: str | Path) -> Path:
    """Write the half-precision variant of the fp32 filter ``src`` to ``out``."""
    from onnxruntime.transformers.float16 import convert_float_to_float16

    model = onnx.load(str(src))
    half = convert_float_to_float16(onnx.load(str(src)), keep_io_types=True)
    _sort_nodes(half.graph)
    _copy_metadata(model, half, "fp16")
    onnx.save(half, str(out))
    return Path(out)


def write_int8(src: str | Path, out: str | Path, calibration: dict[str, np.ndarray]) -> Path:
    """Write the static int8 (QDQ) variant of the fp32 filter ``src`` to ``out``, calibrated on ``calibration``.

    ``calibration``: arrays ``frames`` uint8 (N, 3, H, W, 3), ``speed`` float32 (N, 1), ``u_nom`` float32 (N, 2)
    (``export.check.dataset_inputs``), N >= 1.
    """
    from onnxruntime.quantization import CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if len(calibration.get("speed", ())) == 0:
        raise ValueError("int8 calibration needs at least one state")
    class Calibration(CalibrationDataReader):
        """The calibration states, one per call."""

        def __init__(self) -> None:
            self.next = 0

        def get_next(self) -> dict[str, np.ndarray] | None:
            if self.next >= len(calibration["speed"]):
                return None
            i, self.next = self.next, self.next + 1
            return {name: np.ascontiguousarray(calibration[name][i : i + 1]) for name in INPUT_NAMES}

    model = onnx.load(str(src))
    with tempfile.TemporaryDirectory(prefix="dcbf-int8-") as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
        quantize_static(
            str(pre),
            str(out),
            Calibration(),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
            op_types_to_quantize=list(QUANTISED_OPS),
        )
    quantised = onnx.load(str(out))
    _copy_metadata(model, quantised, "int8")
    onnx.save(quantised, str(out))
    return Path(out)

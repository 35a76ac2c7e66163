"""ONNX export of student filters: one self-describing file per filter, checked against PyTorch.

- ``export.check_student_onnx(path, checkpoint=None)``: the checker (also used by the tests and ``dcbf export``);
- ``export.export_student(checkpoint, out, ...)``: write a checked file (and fp16 / int8 variants);
- ``export.quantise``: the variants.

The file format (input/output names, dtypes, metadata keys) is defined by ``student_edge.runtime``,
the robot-side reader.
It may import ``student_edge`` (the model, checkpoints, the runtime) and ``teacher_drake`` below it, never the
application ``dcbf`` above it.
"""

from export.check import CheckReport, OnnxCheckError, check_student_onnx
from export.writer import ExportResult, export_student

__all__ = ["CheckReport", "ExportResult", "OnnxCheckError", "check_student_onnx", "export_student"]

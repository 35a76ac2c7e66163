"""A probe filter file: a hand-written ONNX graph in the filter format whose output is known in closed form.

u_safe = clip(u_nom + (m / 255) @ W + speed * C, box), where m (3,) are the mean pixel values of the
three history frames (t-2D, t-D, t). Every frame position has its own weights, so a history built in the
wrong order, with the wrong stride or from the wrong frames gives a different command. Built with
``onnx.helper`` in milliseconds: the runtime tests need neither torch nor the exporter.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from student_edge.runtime import SCHEMA_VERSION, FilterSpec

W = np.array([[0.3, -0.2], [-0.5, 0.1], [0.7, 0.4]], np.float32)
"""(3, 2) weight of each history frame's mean (t-2D, t-D, t) on (a, omega)."""
C = np.array([-0.25, 0.05], np.float32)
"""(2,) weight of the speed."""
SPEC = FilterSpec(
    image_height=8,
    image_width=16,
    history_stride=2,
    control_period_s=0.1,
    a_min=-2.0,
    a_max=1.0,
    omega_max=1.5,
    v_max=1.0,
    fov_deg=110.0,
    max_frame_gap_s=0.15,
    stamp_tolerance_s=0.05,
    max_stale_s=0.15,
    head="mlp",
    dataset_config_hash="probe",
    package_version="test",
    schema_version=SCHEMA_VERSION,
    trained=False,
    u_nom_a_min=-2.0,
    u_nom_a_max=1.0,
    u_nom_omega_min=-1.5,
    u_nom_omega_max=1.5,
)


def probe_expected(history: np.ndarray, speed: float, u_nom) -> np.ndarray:
    """The probe's command for a uint8 (3, H, W, 3) history, in float64 (the graph runs float32)."""
    m = history.reshape(3, -1).astype(np.float64).mean(axis=1) / 255.0
    u = np.asarray(u_nom, np.float64) + m @ W.astype(np.float64) + speed * C.astype(np.float64)
    return np.clip(u, [SPEC.a_min, -SPEC.omega_max], [SPEC.a_max, SPEC.omega_max])


def probe_model(
    spec: FilterSpec = SPEC, *, weights: np.ndarray = W, frames_type: int = TensorProto.UINT8, metadata: dict | None = None, clip: bool = True
) -> onnx.ModelProto:
    """The probe graph; ``clip=False`` leaves out its clip to the action box (so only the runtime's own clip holds it)."""
    h, w = spec.image_height, spec.image_width
    inputs = [
        helper.make_tensor_value_info("frames", frames_type, ["B", 3, h, w, 3]),
        helper.make_tensor_value_info("speed", TensorProto.FLOAT, ["B", 1]),
        helper.make_tensor_value_info("u_nom", TensorProto.FLOAT, ["B", 2]),
    ]
    outputs = [helper.make_tensor_value_info("u_safe", TensorProto.FLOAT, ["B", 2])]
    inits = [
        numpy_helper.from_array(np.array([2, 3, 4], np.int64), "axes"),
        numpy_helper.from_array(np.array(255.0, np.float32), "scale"),
        numpy_helper.from_array(weights.astype(np.float32), "W"),
        numpy_helper.from_array(C, "C"),
        numpy_helper.from_array(np.array([spec.a_min, -spec.omega_max], np.float32), "lo"),
        numpy_helper.from_array(np.array([spec.a_max, spec.omega_max], np.float32), "hi"),
    ]
    nodes = [
        helper.make_node("Cast", ["frames"], ["f"], to=TensorProto.FLOAT),
        helper.make_node("ReduceMean", ["f", "axes"], ["m"], keepdims=0),
        helper.make_node("Div", ["m", "scale"], ["mn"]),
        helper.make_node("MatMul", ["mn", "W"], ["img"]),
        helper.make_node("Mul", ["speed", "C"], ["sp"]),
        helper.make_node("Add", ["u_nom", "img"], ["u1"]),
        helper.make_node("Add", ["u1", "sp"], ["u2"]),
    ]
    if clip:
        nodes += [helper.make_node("Max", ["u2", "lo"], ["u3"]), helper.make_node("Min", ["u3", "hi"], ["u_safe"])]
    else:
        nodes += [helper.make_node("Identity", ["u2"], ["u_safe"])]
    graph = helper.make_graph(nodes, "probe", inputs, outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 9
    props = spec.to_metadata() if metadata is None else metadata
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    return model



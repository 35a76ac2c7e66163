"""ONNX probe files for the export tests: a filter file moved by a known offset (``offset_copy``).

A module of its own, not conftest.py: ``from conftest import ...`` picks whichever conftest was
imported last, so it broke when pytest was given this folder beside another with a conftest.
"""

from __future__ import annotations

import numpy as np


def offset_copy(src, out, offset: float):
    """A copy of the filter file ``src`` whose command is moved by ``offset`` on both components, then clipped back into
    the box: a file |offset| from its reference on every state inside the box (an oracle for the parity tolerances)."""
    import onnx
    from onnx import helper, numpy_helper

    model = onnx.load(str(src))
    graph = model.graph
    for node in graph.node:
        node.output[:] = ["u_raw" if o == "u_safe" else o for o in node.output]
        node.input[:] = ["u_raw" if i == "u_safe" else i for i in node.input]
    props = {p.key: p.value for p in model.metadata_props}
    lo = np.array([float(props["a_min"]), -float(props["omega_max"])], np.float32)
    hi = np.array([float(props["a_max"]), float(props["omega_max"])], np.float32)
    graph.initializer.extend([numpy_helper.from_array(np.full(2, offset, np.float32), "probe_offset"), numpy_helper.from_array(lo, "probe_lo"), numpy_helper.from_array(hi, "probe_hi")])
    graph.node.extend([
        helper.make_node("Add", ["u_raw", "probe_offset"], ["u_moved"]),
        helper.make_node("Max", ["u_moved", "probe_lo"], ["u_low"]),
        helper.make_node("Min", ["u_low", "probe_hi"], ["u_safe"]),
    ])
    onnx.save(model, str(out))
    return out


def _rename_output(model, name: str) -> None:
    """Every use of the graph's ``u_safe`` tensor renamed ``name`` (the caller's new nodes write ``u_safe``)."""
    for node in model.graph.node:
        node.output[:] = [name if o == "u_safe" else o for o in node.output]
        node.input[:] = [name if i == "u_safe" else i for i in node.input]


def unclipped_offset_copy(src, out, offset):
    """A copy of the filter file ``src`` whose command is moved by ``offset`` (2,) with no clip after it: a graph that
    emits commands outside the action box wherever the original's lie within |offset| of the box's edge."""
    import onnx
    from onnx import helper, numpy_helper

    model = onnx.load(str(src))
    _rename_output(model, "u_raw")
    model.graph.initializer.append(numpy_helper.from_array(np.asarray(offset, np.float32), "probe_offset"))
    model.graph.node.append(helper.make_node("Add", ["u_raw", "probe_offset"], ["u_safe"]))
    onnx.save(model, str(out))
    return out


def fast_offset_copy(src, out, offset: float, above_mps: float):
    """A copy of the filter file ``src`` whose command is moved by ``offset`` on both components, then clipped back into
    the box, only in states faster than ``above_mps`` (elsewhere it is the original, bit for bit): a file off on
    random inputs (speed up to 1.2 m/s) and exact on dataset states slower than ``above_mps``."""
    import onnx
    from onnx import helper, numpy_helper

    model = onnx.load(str(src))
    _rename_output(model, "u_raw")
    props = {p.key: p.value for p in model.metadata_props}
    lo = np.array([float(props["a_min"]), -float(props["omega_max"])], np.float32)
    hi = np.array([float(props["a_max"]), float(props["omega_max"])], np.float32)
    model.graph.initializer.extend([
        numpy_helper.from_array(np.array(above_mps, np.float32), "probe_above"),
        numpy_helper.from_array(np.full(2, offset, np.float32), "probe_offset"),
        numpy_helper.from_array(lo, "probe_lo"),
        numpy_helper.from_array(hi, "probe_hi"),
    ])
    model.graph.node.extend([
        helper.make_node("Greater", ["speed", "probe_above"], ["probe_fast"]),  # (B, 1) bool
        helper.make_node("Add", ["u_raw", "probe_offset"], ["probe_moved"]),
        helper.make_node("Max", ["probe_moved", "probe_lo"], ["probe_low"]),
        helper.make_node("Min", ["probe_low", "probe_hi"], ["probe_clipped"]),
        helper.make_node("Where", ["probe_fast", "probe_clipped", "u_raw"], ["u_safe"]),
    ])
    onnx.save(model, str(out))
    return out

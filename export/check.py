"""``check_student_onnx``: is this ONNX file a deployable student filter, and does it compute what the student computes?

Checks, in order (structural problems are collected and raised together):

1. inputs are exactly ``frames`` uint8 [B, 3, H, W, 3], ``speed`` float32 [B, 1], ``u_nom`` float32 [B, 2]
   and the output exactly ``u_safe`` float32 [B, 2], with B dynamic and H, W those of the metadata;
2. the metadata carries every ``student_edge.runtime.METADATA_KEYS`` entry with a well-formed value;
3. ``onnx.checker`` (full check, with shape inference) passes;
4. onnxruntime loads it (as ``student_edge.runtime`` does) and gives finite commands inside the action
   box for batches of 1 and of several states;
5. given the checkpoint it was exported from: its metadata agrees with the checkpoint's (the ``head`` entry,
   where present, included), and onnxruntime
   matches PyTorch within ``atol`` (1e-4 by default) on seeded random inputs and, given a dataset folder,
   on real dataset states (history frames, logged speed and nominal command);
6. given a reference ONNX file instead (an fp16 or int8 variant against its fp32 file): the same
   comparison against the reference's outputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx

from student_edge.runtime import INPUT_NAMES, OUTPUT_NAMES, U_NOM_RANGE_KEYS, FilterSpec, open_session, read_spec

PARITY_ATOL = 1e-4
"""Largest |onnxruntime - PyTorch| allowed on any command component of an fp32 export, m/s^2 or rad/s."""
MAX_FRAME_GAP_PERIODS = 1.5
"""``max_frame_gap_s`` = this x T: two frames more than 1.5 control periods apart (one dropped frame) brake."""
STAMP_TOLERANCE_PERIODS = 0.5
"""``stamp_tolerance_s`` = this x T: a history frame within half a period of t-D or t-2D."""
MAX_STALE_PERIODS = 1.5
"""``max_stale_s`` = this x T: one step without a fresh frame is jitter, two are a frozen camera."""
BOX_TOL = 1e-5
"""Slack on the action box for outputs, m/s^2 or rad/s (fp32 rounding of the clamp bounds)."""
_ELEM = {"frames": onnx.TensorProto.UINT8, "speed": onnx.TensorProto.FLOAT, "u_nom": onnx.TensorProto.FLOAT, "u_safe": onnx.TensorProto.FLOAT}


class OnnxCheckError(ValueError):
    """The file is not a valid student filter; ``problems`` lists every reason found."""

    def __init__(self, path: Path, problems: list[str]):
        self.problems = problems
        super().__init__(f"{path} is not a valid student filter file:\n  - " + "\n  - ".join(problems))


class ParityError(OnnxCheckError):
    """The file is a well-formed filter but computes something else than its reference beyond ``atol``."""

    def __init__(self, path: Path, problems: list[str], errors: dict[str, float]):
        self.errors = errors
        """Largest |file - reference| per input set, m/s^2 or rad/s."""
        super().__init__(path, problems)


@dataclass(frozen=True)
class CheckReport:
    """What ``check_student_onnx`` established about one file."""

    path: Path
    size_bytes: int
    spec: FilterSpec
    against: str | None
    """'pytorch' (a checkpoint), 'onnx:<reference file>', or None (structure and runtime only)."""
    atol: float | None
    """Tolerance the parity was held to, m/s^2 or rad/s (None without a comparison)."""
    max_abs_err: dict[str, float] = field(default_factory=dict)
    """Largest |file - reference| over command components per input set ('random', 'dataset')."""
    samples: dict[str, int] = field(default_factory=dict)
    """States compared per input set."""
    dataset_hash_matches: bool | None = None
    """Whether the dataset used for real inputs is the one the file was trained on (None: no dataset)."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "size_bytes": self.size_bytes,
            "trained": self.spec.trained,
            "against": self.against,
            "atol": self.atol,
            "max_abs_err": dict(self.max_abs_err),
            "samples": dict(self.samples),
            "dataset_hash_matches": self.dataset_hash_matches,
        }


def _dims(value_info: onnx.ValueInfoProto) -> list[int | str | None]:
    """Each dim as an int (fixed), its symbol (dynamic) or None (unknown)."""
    return [d.dim_value if d.HasField("dim_value") else (d.dim_param or None) for d in value_info.type.tensor_type.shape.dim]


def _structure_problems(model: onnx.ModelProto) -> tuple[list[str], FilterSpec | None]:
    problems: list[str] = []
    props = {p.key: p.value for p in model.metadata_props}
    spec = None
    try:
        spec = FilterSpec.from_metadata(props)
    except ValueError as err:
        problems.append(str(err))
    absent = [key for key in U_NOM_RANGE_KEYS if key not in props]  # the runtime reads older files without them; export writes them
    if absent:
        problems.append(f"metadata is missing key(s) {absent} (the range of u_nom the training data covered); re-export the file with `dcbf export`")
    names_in = [i.name for i in model.graph.input]
    names_out = [o.name for o in model.graph.output]
    if names_in != list(INPUT_NAMES):
        problems.append(f"inputs are {names_in}, expected {list(INPUT_NAMES)}")
    if names_out != list(OUTPUT_NAMES):
        problems.append(f"outputs are {names_out}, expected {list(OUTPUT_NAMES)}")
    h, w = (spec.image_height, spec.image_width) if spec else (None, None)
    expected = {"frames": [3, h, w, 3], "speed": [1], "u_nom": [2], "u_safe": [2]}
    for vi in [*model.graph.input, *model.graph.output]:
        if vi.name not in _ELEM:
            continue
        elem = vi.type.tensor_type.elem_type
        if elem != _ELEM[vi.name]:
            problems.append(
                f"{vi.name!r} has element type {onnx.TensorProto.DataType.Name(elem)}, expected {onnx.TensorProto.DataType.Name(_ELEM[vi.name])}"
            )
        dims = _dims(vi)
        want = expected[vi.name]
        if len(dims) != len(want) + 1:
            problems.append(f"{vi.name!r} has rank {len(dims)} (dims {dims}), expected [B, {', '.join(map(str, want))}]")
            continue
        if isinstance(dims[0], int):
            problems.append(f"{vi.name!r} has a fixed batch size {dims[0]}; the batch dimension must be dynamic")
        if any(d is not None and x is not None and d != x for d, x in zip(dims[1:], want)):
            problems.append(f"{vi.name!r} has dims {dims}, expected [B, {', '.join(map(str, want))}] (from the metadata)")
    return problems, spec


def random_inputs(spec: FilterSpec, n: int, seed: int) -> dict[str, np.ndarray]:
    """``n`` seeded random states: uniform uint8 frames, speed in [0, 1.2] m/s, commands in a box 20 % wider than the action box."""
    rng = np.random.default_rng(seed)
    lo = np.array([spec.a_min, -spec.omega_max])
    hi = np.array([spec.a_max, spec.omega_max])
    pad = 0.2 * (hi - lo)
    return {
        "frames": rng.integers(0, 256, (n, 3, spec.image_height, spec.image_width, 3), dtype=np.uint8),
        "speed": rng.uniform(0.0, 1.2, (n, 1)).astype(np.float32),
        "u_nom": rng.uniform(lo - pad, hi + pad, (n, 2)).astype(np.float32),
    }


def dataset_inputs(dataset: str | Path, spec: FilterSpec, n: int, seed: int) -> tuple[dict[str, np.ndarray], bool]:
    """Up to ``n`` seeded dataset states (history frames, logged speed and u_nom) and whether the dataset's config hash is the file's."""
    from teacher_drake.dataset.store import open_dataset

    ds = open_dataset(dataset)
    if tuple(ds.image_shape) != (spec.image_height, spec.image_width):
        raise ValueError(f"dataset {dataset} has {ds.image_shape[1]}x{ds.image_shape[0]} frames, the file takes {spec.image_width}x{spec.image_height}")
    if ds.n_transitions == 0:
        raise ValueError(f"dataset {dataset} holds no transitions")
    rng = np.random.default_rng(seed)
    rows = np.sort(rng.choice(ds.n_transitions, size=min(n, ds.n_transitions), replace=False))
    inputs = {
        "frames": np.ascontiguousarray(ds.history_frames(rows), dtype=np.uint8),
        "speed": np.asarray(ds.read("speed", rows), np.float32).reshape(-1, 1),
        "u_nom": np.asarray(ds.read("u_nom", rows), np.float32).reshape(-1, 2),
    }
    return inputs, ds.config_hash == spec.dataset_config_hash


def _run_batched(fn, inputs: dict[str, np.ndarray], batch: int = 32) -> np.ndarray:
    n = len(inputs["speed"])
    if n == 0:
        return np.zeros((0, 2), np.float32)
    return np.concatenate([fn({k: v[i : i + batch] for k, v in inputs.items()}) for i in range(0, n, batch)])


def _torch_fn(net):
    import torch

    def call(feed: dict[str, np.ndarray]) -> np.ndarray:
        with torch.no_grad():
            return net(*(torch.from_numpy(np.ascontiguousarray(feed[k])) for k in INPUT_NAMES)).numpy()

    return call


def _meta_problems(spec: FilterSpec, meta: dict[str, Any], config) -> list[str]:
    """Disagreements between the file's metadata and the checkpoint it claims to come from."""
    problems = []
    expected = {
        "image_height": config.image_height,
        "image_width": config.image_width,
        "a_min": config.a_min,
        "a_max": config.a_max,
        "omega_max": config.omega_max,
    }
    expected["v_max"] = config.v_max
    expected["head"] = config.head
    for key in ("history_stride", "control_period_s", "fov_deg"):
        if key in meta:
            expected[key] = meta[key]
    if "control_period_s" in meta:
        period = float(meta["control_period_s"])
        expected["max_frame_gap_s"] = MAX_FRAME_GAP_PERIODS * period
        expected["stamp_tolerance_s"] = STAMP_TOLERANCE_PERIODS * period
        expected["max_stale_s"] = MAX_STALE_PERIODS * period
    if "trained" in meta:
        expected["trained"] = bool(meta["trained"])
    if meta.get("dataset_config_hash"):
        expected["dataset_config_hash"] = meta["dataset_config_hash"]
    for key, want in expected.items():
        got = getattr(spec, key)
        same = abs(got - float(want)) <= 1e-9 * max(1.0, abs(float(want))) if isinstance(got, float) else got == want
        if not same:
            problems.append(f"metadata {key}={got!r} but the checkpoint has {want!r}")
    return problems


def check_student_onnx(
    path: str | Path,
    checkpoint=None,
    *,
    dataset: str | Path | None = None,
    reference: str | Path | None = None,
    atol: float = PARITY_ATOL,
    samples: int = 64,
    seed: int = 0,
    parity_on: Sequence[str] | None = None,
) -> CheckReport:
    """Validate a student filter file (see the module docstring); raises ``OnnxCheckError`` (a ValueError) on any problem.

    Args:
        path: the ONNX file.
        checkpoint: what the file was exported from, for the PyTorch parity check: a checkpoint path,
            'student:SCENE', or a ``StudentNet`` in memory (an ``--untrained`` export). None skips it.
        dataset: a dataset folder (``dcbf collect`` output) for parity on real states; None: random inputs only.
        reference: an ONNX filter file to compare against instead of PyTorch (variants against their fp32 file).
        atol: parity tolerance, m/s^2 or rad/s.
        samples: random states (and at most as many dataset states) compared.
        seed: seed of the random states and of the dataset rows.
        parity_on: the input sets ('random', 'dataset') held to ``atol`` (default all; the others' errors are
            only reported). A parity failure raises ``ParityError``.
    """
    path = Path(path)
    if checkpoint is not None and reference is not None:
        raise ValueError("check_student_onnx compares against a checkpoint or a reference file, not both")
    if not path.is_file():
        raise OnnxCheckError(path, ["no such file"])
    try:
        model = onnx.load(str(path))
    except Exception as err:  # DecodeError and friends
        raise OnnxCheckError(path, [f"onnx.load: {type(err).__name__}: {err}"]) from None
    problems, spec = _structure_problems(model)
    try:
        onnx.checker.check_model(model, full_check=True)
    except Exception as err:  # onnx raises ValidationError, InferenceError ...
        problems.append(f"onnx.checker: {type(err).__name__}: {err}")
    if problems:
        raise OnnxCheckError(path, problems)
    assert spec is not None
    try:
        session = open_session(path)
    except ValueError as err:
        raise OnnxCheckError(path, [str(err)]) from None

    def ort_fn(feed: dict[str, np.ndarray]) -> np.ndarray:
        return session.run(list(OUTPUT_NAMES), feed)[0]

    input_sets = {"random": random_inputs(spec, samples, seed)}
    hash_matches = None
    if dataset is not None:
        try:
            input_sets["dataset"], hash_matches = dataset_inputs(dataset, spec, samples, seed)
        except ValueError as err:
            raise OnnxCheckError(path, [f"dataset inputs: {err}"]) from None
    outputs = {}
    for name, inputs in input_sets.items():
        out = np.concatenate([ort_fn({k: v[:1] for k, v in inputs.items()}), _run_batched(ort_fn, {k: v[1:] for k, v in inputs.items()})])
        if out.shape != (len(inputs["speed"]), 2) or out.dtype != np.float32:
            raise OnnxCheckError(path, [f"onnxruntime returned {out.dtype} {out.shape} for {len(inputs['speed'])} {name} states, expected float32 (B, 2)"])
        if not np.isfinite(out).all():
            raise OnnxCheckError(path, [f"non-finite commands on {name} inputs"])
        lo = np.array([spec.a_min, -spec.omega_max]) - BOX_TOL
        hi = np.array([spec.a_max, spec.omega_max]) + BOX_TOL
        if ((out < lo) | (out > hi)).any():
            raise OnnxCheckError(path, [f"commands outside the action box on {name} inputs (min {out.min(0)}, max {out.max(0)})"])
        outputs[name] = out

    against, reference_fn = None, None
    if checkpoint is not None:
        net, meta = _load_net(checkpoint)
        meta_problems = _meta_problems(spec, meta, net.config)
        if meta_problems:
            raise OnnxCheckError(path, meta_problems)
        against, reference_fn = "pytorch", _torch_fn(net)
    elif reference is not None:
        try:
            ref_session = open_session(reference)
            ref_spec = read_spec(ref_session)
        except ValueError as err:
            raise OnnxCheckError(path, [f"reference {reference}: {err}"]) from None
        if ref_spec != spec:
            raise OnnxCheckError(path, [f"metadata differs from the reference {reference}: {spec} vs {ref_spec}"])
        against = f"onnx:{reference}"

        def reference_fn(feed: dict[str, np.ndarray]) -> np.ndarray:
            return ref_session.run(list(OUTPUT_NAMES), feed)[0]

    errors: dict[str, float] = {}
    if reference_fn is not None:
        for name, inputs in input_sets.items():
            errors[name] = float(np.abs(outputs[name].astype(np.float64) - _run_batched(reference_fn, inputs)).max())
        held = [name for name in errors if parity_on is None or name in parity_on]
        bad = [f"max |onnxruntime - {against}| = {errors[name]:.3g} on {name} inputs exceeds {atol:g}" for name in held if not errors[name] <= atol]
        if bad:
            raise ParityError(path, bad, {name: errors[name] for name in held})
    return CheckReport(
        path=path,
        size_bytes=path.stat().st_size,
        spec=spec,
        against=against,
        atol=atol if reference_fn is not None else None,
        max_abs_err=errors,
        samples={name: len(inputs["speed"]) for name, inputs in input_sets.items()},
        dataset_hash_matches=hash_matches,
    )


def _load_net(checkpoint):
    """(StudentNet, meta) from a checkpoint spec or an in-memory net (meta then holds only what the net knows)."""
    from student_edge.model import StudentNet

    if isinstance(checkpoint, StudentNet):
        return checkpoint.eval(), {}
    from student_edge.checkpoint import load_student

    return load_student(checkpoint)

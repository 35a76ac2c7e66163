"""Writing a student filter as one self-describing ONNX file, kept only once ``check_student_onnx`` passes.

``torch.onnx.export`` (the torch.export-based exporter) traces ``StudentNet.forward``, which
already holds the preprocessing (uint8 HWC RGB -> normalised float NCHW) and the clip to the
action box, and leaves out the visibility head. The batch dimension is dynamic; weights are
stored inside the file (no external data). The metadata (``student_edge.runtime.FilterSpec``)
comes from the checkpoint, plus ``model_config`` (the architecture, JSON), ``head`` (``StudentConfig.head``:
'mlp' or 'safe-set') and ``precision``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from export.check import MAX_FRAME_GAP_PERIODS, MAX_STALE_PERIODS, PARITY_ATOL, STAMP_TOLERANCE_PERIODS, CheckReport, ParityError, check_student_onnx, dataset_inputs
from student_edge.runtime import INPUT_NAMES, OUTPUT_NAMES, SCHEMA_VERSION, FilterSpec

OPSET = 18
"""ONNX opset of written files (onnxruntime >= 1.16 runs it)."""
VARIANTS = ("fp16", "int8")
VARIANT_ATOL = {"fp16": 0.005, "int8": 0.02}
"""Largest |variant - fp32 file| a variant may show on a command component on dataset states (random states without
a dataset), m/s^2 or rad/s. A variant further off is not written: 0.02 is 1/150 of the action range, small beside the
corrections the filter makes; the measured error is reported either way."""
EXPORTER_LOGGERS = ("onnxscript", "onnx_ir")
"""The exporter's optimiser logs every graph pass at INFO (about 30 lines per file): shown only at DEBUG."""
CALIBRATION_SAMPLES = 256
"""Dataset states the int8 variant is calibrated on."""

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExportResult:
    """Files written by ``export_student`` and what the checker established about each."""

    reports: dict[str, CheckReport]
    """'fp32' and each written variant -> its check report (``report.path`` is the file)."""
    skipped: dict[str, str] = field(default_factory=dict)
    """Each variant asked for but not written -> why (its error beyond ``VARIANT_ATOL``)."""

    def to_dict(self) -> dict[str, Any]:
        return {**{name: r.to_dict() for name, r in self.reports.items()}, **({"skipped": dict(self.skipped)} if self.skipped else {})}


def filter_spec(meta: dict[str, Any], config) -> FilterSpec:
    """The file metadata for a student with ``config`` (a ``StudentConfig``) and checkpoint ``meta``.

    The timing allowances are in control periods T: a frame gap over 1.5 T brakes (one dropped frame), a
    history frame may be T / 2 from t-D, and 1.5 T without a fresh frame is a stale camera. The u_nom range is
    the action box (``u_nom_*``).
    """
    period = float(meta["control_period_s"])
    return FilterSpec(
        image_height=config.image_height,
        image_width=config.image_width,
        history_stride=int(meta["history_stride"]),
        control_period_s=float(meta["control_period_s"]),
        a_min=config.a_min,
        a_max=config.a_max,
        omega_max=config.omega_max,
        v_max=config.v_max,
        fov_deg=float(meta["fov_deg"]),
        max_frame_gap_s=MAX_FRAME_GAP_PERIODS * period,
        stamp_tolerance_s=STAMP_TOLERANCE_PERIODS * period,
        max_stale_s=MAX_STALE_PERIODS * period,
        head=config.head,
        dataset_config_hash=str(meta.get("dataset_config_hash") or "none"),
        package_version=str(meta.get("package_version") or "unknown"),
        schema_version=SCHEMA_VERSION,
        trained=bool(meta.get("trained")),
        # The training data's nominal commands all lie in the action box: the nominal policies clip to it and
        # augmentation draws inside it. The runtime clamps a u_nom outside this range and brakes far outside it.
        u_nom_a_min=config.a_min,
        u_nom_a_max=config.a_max,
        u_nom_omega_min=-config.omega_max,
        u_nom_omega_max=config.omega_max,
    )


@contextlib.contextmanager
def exporter_logs_at_debug() -> Iterator[None]:
    """While exporting, the optimiser's INFO lines (``EXPORTER_LOGGERS``) show only where DEBUG is enabled for them."""
    loggers = [logging.getLogger(name) for name in EXPORTER_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        if not lg.isEnabledFor(logging.DEBUG):
            lg.setLevel(logging.WARNING)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def set_metadata(model, spec: FilterSpec, extra: dict[str, str]) -> None:
    """Replace ``model.metadata_props`` (an ``onnx.ModelProto``) with ``spec`` and ``extra``."""
    del model.metadata_props[:]
    for key, value in {**spec.to_metadata(), **extra}.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value


def write_onnx(net, spec: FilterSpec, out: str | Path) -> Path:
    """Export ``net`` (a ``StudentNet``) to ``out`` with ``spec`` as metadata; no check (``export_student`` checks)."""
    import onnx
    import torch

    out = Path(out)
    cfg = net.config
    example = (
        torch.zeros(2, 3, cfg.image_height, cfg.image_width, 3, dtype=torch.uint8),
        torch.zeros(2, 1),
        torch.zeros(2, 2),
    )
    batch = torch.export.Dim("batch")
    # The exporter logs a warning per torchvision operator it cannot register; the student uses none.
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    with warnings.catch_warnings(), exporter_logs_at_debug():  # the exporter's own deprecation and axis-naming notes, not about our model
        for category in (FutureWarning, UserWarning, DeprecationWarning):
            warnings.filterwarnings("ignore", category=category, module=r"(torch|onnxscript|copyreg)")
        torch.onnx.export(
            net.eval(),
            example,
            str(out),
            input_names=list(INPUT_NAMES),
            output_names=list(OUTPUT_NAMES),
            dynamic_shapes={name: {0: batch} for name in INPUT_NAMES},
            opset_version=OPSET,
            dynamo=True,
            external_data=False,
            verbose=False,
        )
    model = onnx.load(str(out))
    set_metadata(model, spec, {"model_config": json.dumps(cfg.to_dict(), sort_keys=True), "precision": "fp32"})
    onnx.save(model, str(out))
    return out


def _keep_if_checked(out: Path, write: Callable[[Path], object], check: Callable[[Path], CheckReport]) -> CheckReport:
    """Write to a temporary file beside ``out``, check it, and only then move it to ``out`` (a failing file is deleted)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp.onnx")
    try:
        write(tmp)
        report = check(tmp)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return replace(report, path=out)


def variant_path(out: str | Path, variant: str) -> Path:
    """Where a variant of ``out`` goes: filter.onnx -> filter.fp16.onnx."""
    out = Path(out)
    return out.with_name(f"{out.stem}.{variant}{out.suffix or '.onnx'}")


def export_student(
    checkpoint: str | Path | None,
    out: str | Path,
    *,
    untrained: bool = False,
    seed: int = 0,
    dataset: str | Path | None = None,
    variants: Sequence[str] = (),
    samples: int = 64,
) -> ExportResult:
    """Export a student to ``out`` and, optionally, its fp16 / int8 variants beside it; every file is checked.

    Args:
        checkpoint: a checkpoint path or 'student:SCENE'; None with ``untrained``.
        out: the fp32 file to write (an existing file is replaced only by a file that passed the check).
        untrained: export ``default_student(seed)`` (default architecture and camera size, marked untrained).
        seed: weight seed of the untrained student; seed of the checker's random inputs.
        dataset: a dataset folder: real states for the parity checks, and the int8 calibration set.
        variants: any of 'fp16', 'int8' (int8 needs ``dataset``), each checked against the fp32 file; one
            further than ``VARIANT_ATOL`` from it on dataset states (random states without a dataset) is not
            written (``ExportResult.skipped`` and a warning say why, and an older file at its path is removed,
            since it belongs to another fp32 file).
        samples: states per parity check.

    Raises ValueError (``OnnxCheckError`` when the fp32 file, or a variant's structure, fails its check; nothing is left at its path).
    """
    from student_edge.checkpoint import default_meta, load_student
    from student_edge.model import default_student

    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ValueError(f"unknown variant(s) {unknown} (known: {', '.join(VARIANTS)})")
    if "int8" in variants and dataset is None:
        raise ValueError("the int8 variant is calibrated on dataset states: pass a dataset folder (--dataset DIR)")
    if untrained == (checkpoint is not None):
        raise ValueError("export either a checkpoint (path or student:SCENE) or --untrained, not both or neither")
    if untrained:
        net = default_student(seed)
        meta = default_meta(net.config)
        source: Any = net
    else:
        net, meta = load_student(checkpoint)  # type: ignore[arg-type]
        source = checkpoint
    spec = filter_spec(meta, net.config)
    out = Path(out)
    reports = {
        "fp32": _keep_if_checked(
            out,
            lambda p: write_onnx(net, spec, p),
            lambda p: check_student_onnx(p, source, dataset=dataset, atol=PARITY_ATOL, samples=samples, seed=seed),
        )
    }
    _log.info("wrote %s (%d bytes), max |onnxruntime - pytorch| %s", out, reports["fp32"].size_bytes, reports["fp32"].max_abs_err)
    from export import quantise

    skipped: dict[str, str] = {}
    held_on = ("dataset",) if dataset is not None else ("random",)
    for variant in variants:
        target = variant_path(out, variant)
        if variant == "fp16":
            write: Callable[[Path], object] = lambda p: quantise.write_fp16(out, p)
        else:
            calibration, _ = dataset_inputs(dataset, spec, CALIBRATION_SAMPLES, seed + 1)  # type: ignore[arg-type]
            write = lambda p, c=calibration: quantise.write_int8(out, p, c)
        try:
            reports[variant] = _keep_if_checked(
                target,
                write,
                lambda p, v=variant: check_student_onnx(p, reference=out, dataset=dataset, atol=VARIANT_ATOL[v], samples=samples, seed=seed, parity_on=held_on),
            )
        except ParityError as err:
            stale = target.is_file()
            target.unlink(missing_ok=True)
            errs = ", ".join(f"{k} {v:.3g}" for k, v in err.errors.items())
            skipped[variant] = (f"{target.name} not written: max |{variant} - fp32| on {held_on[0]} states exceeds {VARIANT_ATOL[variant]:g} "
                                f"(measured: {errs})" + ("; the older file there was removed" if stale else ""))
            _log.warning("%s", skipped[variant])
            continue
        _log.info("wrote %s (%d bytes), max |%s - fp32| %s", target, reports[variant].size_bytes, variant, reports[variant].max_abs_err)
    return ExportResult(reports, skipped)

"""dcbf export and export.check_student_onnx: round trip with parity 1e-4, metadata, rejections, variants, student:SCENE."""

from __future__ import annotations

import json
import shutil

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

import student_edge.checkpoint as checkpoint_module
from dcbf.cli import main
from export import OnnxCheckError, check_student_onnx, export_student
from export.check import dataset_inputs, random_inputs
from export.writer import VARIANT_ATOL, _keep_if_checked
from student_edge.checkpoint import load_student
from onnx_probes import fast_offset_copy, offset_copy, unclipped_offset_copy
from student_edge.runtime import METADATA_KEYS, SafetyFilter
from teacher_drake.dataset.store import open_dataset


def _session(path):
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def _torch(net, inputs):
    with torch.no_grad():
        return net(*(torch.from_numpy(inputs[k]) for k in ("frames", "speed", "u_nom"))).numpy()


def _copy_with(path, tmp_path, name, edit):
    model = onnx.load(str(path))
    edit(model)
    out = tmp_path / name
    onnx.save(model, str(out))
    return out


def test_round_trip_matches_pytorch_on_random_and_dataset_states(exported, random_checkpoint, tiny_dataset):
    result, folder = exported
    report = result.reports["fp32"]
    assert report.path == folder / "filter.onnx" and report.against == "pytorch"
    assert report.samples["dataset"] == 24 and report.samples["random"] == 64
    assert max(report.max_abs_err.values()) <= 1e-4
    # independently of the checker: onnxruntime against PyTorch, batch 1 and batch 24
    net, _ = load_student(random_checkpoint)
    spec = report.spec
    session = _session(report.path)
    real, matches = dataset_inputs(tiny_dataset, spec, 64, seed=3)
    assert matches
    for inputs in (real, random_inputs(spec, 16, seed=5)):
        ours = session.run(["u_safe"], inputs)[0]
        ref = _torch(net, inputs)
        np.testing.assert_allclose(ours, ref, atol=1e-4, rtol=0)
        np.testing.assert_allclose(session.run(["u_safe"], {k: v[:1] for k, v in inputs.items()})[0], ref[:1], atol=1e-4, rtol=0)
    # the comparison is not vacuous: commands depend on the frames and mostly lie inside the box
    same_cmd = {k: v.copy() for k, v in real.items()}
    same_cmd["speed"][:] = 0.5
    same_cmd["u_nom"][:] = (0.0, 0.0)
    out = session.run(["u_safe"], same_cmd)[0]
    assert out.std(axis=0).min() > 1e-3
    inside = (out[:, 0] > spec.a_min + 1e-3) & (out[:, 0] < spec.a_max - 1e-3) & (np.abs(out[:, 1]) < spec.omega_max - 1e-3)
    assert inside.mean() > 0.5


def test_safe_set_student_round_trip_matches_pytorch_and_names_its_head(tmp_path, tiny_dataset, exported, random_safe_set_checkpoint):
    """The safe-set graph (projection included) through export_student: parity 1e-4 on random and dataset states,
    ``head`` in the metadata for both heads, and the projection actually moves commands (the half-planes cut the box)."""
    ckpt = random_safe_set_checkpoint
    net, _ = load_student(ckpt)
    report = export_student(ckpt, tmp_path / "safe.onnx", dataset=tiny_dataset).reports["fp32"]
    assert report.against == "pytorch" and max(report.max_abs_err.values()) <= 1e-4
    heads = {name: {p.key: p.value for p in onnx.load(str(path)).metadata_props}["head"] for name, path in (("safe-set", report.path), ("mlp", exported[0].reports["fp32"].path))}
    assert heads == {"safe-set": "safe-set", "mlp": "mlp"}
    def relabel_head(model):
        next(p for p in model.metadata_props if p.key == "head").value = "mlp"

    mislabelled = _copy_with(report.path, tmp_path, "mislabelled.onnx", relabel_head)
    with pytest.raises(OnnxCheckError, match="head"):
        check_student_onnx(mislabelled, ckpt)
    inputs = random_inputs(report.spec, 64, seed=2)
    boxed = net.clip_to_box(torch.from_numpy(inputs["u_nom"]), torch.from_numpy(inputs["speed"])).numpy()
    moved = np.abs(_session(report.path).run(["u_safe"], inputs)[0] - boxed).max(axis=1) > 1e-3
    assert moved.mean() > 0.05


def test_file_describes_itself(exported, random_checkpoint, tiny_dataset):
    path = exported[0].reports["fp32"].path
    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    assert set(METADATA_KEYS) <= set(props)
    _, meta = load_student(random_checkpoint)
    ds = open_dataset(tiny_dataset)
    assert props["dataset_config_hash"] == ds.config_hash == meta["dataset_config_hash"]
    assert (int(props["image_height"]), int(props["image_width"]), int(props["history_stride"])) == (40, 80, 3)
    assert float(props["control_period_s"]) == 0.1 and float(props["fov_deg"]) == 110.0
    assert (float(props["a_min"]), float(props["a_max"]), float(props["omega_max"])) == (-2.0, 1.0, 1.5)
    assert props["trained"] == "true" and props["schema_version"] == "2" and props["precision"] == "fp32"
    assert float(props["v_max"]) == 1.0 and props["head"] == "mlp"
    # the training data's u_nom range: the action box (nominal policies clip to it, augmentation draws inside it)
    assert [float(props[k]) for k in ("u_nom_a_min", "u_nom_a_max", "u_nom_omega_min", "u_nom_omega_max")] == [-2.0, 1.0, -1.5, 1.5]
    # timing allowances in control periods T (0.1 s): a gap of 1.5 T (not 1.5 D T), a history frame within T / 2 of
    # t-D, one step without a fresh frame
    assert float(props["max_frame_gap_s"]) == pytest.approx(0.15) and float(props["stamp_tolerance_s"]) == pytest.approx(0.05)
    assert float(props["max_stale_s"]) == pytest.approx(0.15)
    assert json.loads(props["model_config"]) == meta["model_config"]
    assert not list(path.parent.glob("*.data")) and not list(path.parent.glob(".*tmp*"))  # one file, no leftovers
    assert path.stat().st_size < 4e6
    names = [n.op_type for n in model.graph.node]
    assert "Gemm" in names or "MatMul" in names
    assert len(model.graph.output) == 1  # the visibility head is not in the graph
    # B is dynamic
    for b in (1, 5):
        feed = random_inputs(SafetyFilter(path).spec, b, seed=b)
        assert _session(path).run(["u_safe"], feed)[0].shape == (b, 2)


@pytest.mark.parametrize("key", METADATA_KEYS)
def test_checker_rejects_a_missing_metadata_key(untrained_file, tmp_path, key):
    def drop(model):
        keep = [(p.key, p.value) for p in model.metadata_props if p.key != key]
        del model.metadata_props[:]
        for k, v in keep:
            entry = model.metadata_props.add()
            entry.key, entry.value = k, v

    bad = _copy_with(untrained_file, tmp_path, "missing.onnx", drop)
    with pytest.raises(OnnxCheckError, match=key):
        check_student_onnx(bad)


def test_checker_rejects_wrong_input_dtype_names_and_fixed_batch(untrained_file, tmp_path):
    def float_frames(model):
        model.graph.input[0].type.tensor_type.elem_type = onnx.TensorProto.FLOAT

    with pytest.raises(OnnxCheckError, match="'frames' has element type FLOAT, expected UINT8"):
        check_student_onnx(_copy_with(untrained_file, tmp_path, "float.onnx", float_frames))

    def fixed_batch(model):
        for vi in [*model.graph.input, *model.graph.output]:
            vi.type.tensor_type.shape.dim[0].dim_value = 1

    with pytest.raises(OnnxCheckError, match="batch dimension must be dynamic"):
        check_student_onnx(_copy_with(untrained_file, tmp_path, "fixed.onnx", fixed_batch))

    def bad_flag(model):
        for p in model.metadata_props:
            if p.key == "trained":
                p.value = "True"

    with pytest.raises(OnnxCheckError, match="trained"):
        check_student_onnx(_copy_with(untrained_file, tmp_path, "flag.onnx", bad_flag))
    (tmp_path / "junk.onnx").write_bytes(b"\x08\x01junk")
    with pytest.raises(OnnxCheckError, match="onnx.load"):
        check_student_onnx(tmp_path / "junk.onnx")


def test_checker_rejects_a_file_from_another_checkpoint(untrained_file, random_checkpoint):
    with pytest.raises(OnnxCheckError, match="exceeds 0.0001|checkpoint has"):
        check_student_onnx(untrained_file, random_checkpoint)


def test_untrained_export_is_marked_and_passes_its_own_check(untrained_file):
    report = check_student_onnx(untrained_file)
    assert report.spec.trained is False and report.spec.dataset_config_hash == "none"
    assert (report.spec.image_height, report.spec.image_width) == (40, 80)
    assert report.size_bytes < 4e6


def test_a_failing_file_is_not_left_behind(untrained_file, tmp_path):
    """The writer keeps a file only after the checker passed; an existing good file survives a failed export."""
    out = tmp_path / "filter.onnx"

    def write_broken(p):
        shutil.copy(untrained_file, p)
        model = onnx.load(str(p))
        model.graph.input[1].type.tensor_type.elem_type = onnx.TensorProto.DOUBLE
        onnx.save(model, str(p))

    with pytest.raises(OnnxCheckError, match="'speed' has element type DOUBLE"):
        _keep_if_checked(out, write_broken, check_student_onnx)
    assert list(tmp_path.iterdir()) == []
    shutil.copy(untrained_file, out)
    before = out.read_bytes()
    with pytest.raises(OnnxCheckError):
        _keep_if_checked(out, write_broken, check_student_onnx)
    assert out.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["filter.onnx"]


def test_one_dropped_frame_brakes_the_exported_file(exported):
    """The exported max_frame_gap_s in use: frames 2 T apart (one dropped) brake; 1.5 T is still accepted."""
    from student_edge.runtime import FailSafeWarning

    filt = SafetyFilter(exported[0].reports["fp32"].path)
    frame = np.full((40, 80, 3), 90, np.uint8)
    filt.step(frame, 0.3, (0.1, 0.0), stamp_s=0.0)
    filt.step(frame + 1, 0.3, (0.1, 0.0), stamp_s=0.15)
    assert filt.last_fail_safe is None
    with pytest.warns(FailSafeWarning, match="frame gap"):
        filt.step(frame + 2, 0.3, (0.1, 0.0), stamp_s=0.35)


@pytest.mark.parametrize(
    "key, value",
    [("history_stride", "2"), ("control_period_s", "0.12"), ("fov_deg", "90.0"), ("v_max", "2.0"), ("head", "safe-set"), ("max_frame_gap_s", "0.45"),
     ("stamp_tolerance_s", "0.02"), ("max_stale_s", "0.5"), ("a_max", "2.0")],
)
def test_checker_rejects_metadata_that_disagrees_with_the_checkpoint(exported, random_checkpoint, tmp_path, key, value):
    """The same graph with one metadata value edited is refused against its checkpoint, naming the key."""

    def edit(model):
        for p in model.metadata_props:
            if p.key == key:
                p.value = value

    bad = _copy_with(exported[0].reports["fp32"].path, tmp_path, "edited.onnx", edit)
    with pytest.raises(OnnxCheckError, match=f"metadata {key}=.*checkpoint has"):
        check_student_onnx(bad, random_checkpoint)


def test_parity_is_held_to_1e_4(exported, random_checkpoint, tmp_path):
    """A file 1e-3 from PyTorch on every state is refused against its checkpoint; one 2e-5 away passes."""
    path = exported[0].reports["fp32"].path
    with pytest.raises(OnnxCheckError, match=r"exceeds 0\.0001"):
        check_student_onnx(offset_copy(path, tmp_path / "off.onnx", 1e-3), random_checkpoint)
    report = check_student_onnx(offset_copy(path, tmp_path / "near.onnx", 2e-5), random_checkpoint)
    assert 1e-5 < max(report.max_abs_err.values()) <= 1e-4


@pytest.mark.parametrize("offset", [(-0.5, 0.0), (0.5, 0.0), (0.0, -0.5), (0.0, 0.5)], ids=["a-low", "a-high", "omega-low", "omega-high"])
def test_a_graph_without_its_clip_is_refused_on_either_side_of_the_box(untrained_file, tmp_path, offset):
    """The pass-through file moved by 0.5 on one axis with no clip after it: on the seeded random states (commands in a box
    20 % wider than the action box, so many clipped to its edges) it emits commands 0.5 outside one side of the box."""
    from student_edge.runtime import SafetyFilter

    bad = unclipped_offset_copy(untrained_file, tmp_path / "unclipped.onnx", offset)
    spec = SafetyFilter(untrained_file).spec
    inputs = random_inputs(spec, 64, seed=0)
    out = _session(bad).run(["u_safe"], inputs)[0]
    lo, hi = np.array([spec.a_min, -spec.omega_max]), np.array([spec.a_max, spec.omega_max])
    axis = 0 if offset[0] else 1
    beyond = (lo[axis] - out[:, axis]) if sum(offset) < 0 else (out[:, axis] - hi[axis])
    assert beyond.max() == pytest.approx(0.5, abs=1e-5) and np.all((out[:, 1 - axis] >= lo[1 - axis]) & (out[:, 1 - axis] <= hi[1 - axis]))
    with pytest.raises(OnnxCheckError, match="commands outside the action box on random inputs"):
        check_student_onnx(bad)


def test_parity_on_holds_only_the_named_input_sets(untrained_file, tiny_dataset, tmp_path):
    """A file 0.1 off the pass-through file in states faster than 1.05 m/s (random inputs reach 1.2 m/s; the dataset's
    states are slower than 1 m/s, where it is the same graph): refused on random inputs by default, passed with
    parity_on=('dataset',), its random error still reported."""
    from export.check import ParityError

    probe = fast_offset_copy(untrained_file, tmp_path / "fast.onnx", 0.1, 1.05)
    assert float(open_dataset(tiny_dataset).read("speed", slice(0, 24)).max()) < 1.0
    with pytest.raises(ParityError, match="on random inputs exceeds") as refused:
        check_student_onnx(probe, reference=untrained_file, dataset=tiny_dataset)
    assert refused.value.errors["dataset"] == 0.0 and refused.value.errors["random"] == pytest.approx(0.1, abs=1e-5)
    report = check_student_onnx(probe, reference=untrained_file, dataset=tiny_dataset, parity_on=("dataset",))
    assert report.max_abs_err["dataset"] == 0.0 and report.max_abs_err["random"] == pytest.approx(0.1, abs=1e-5)
    with pytest.raises(ParityError, match="on random inputs exceeds"):
        check_student_onnx(probe, reference=untrained_file, dataset=tiny_dataset, parity_on=("random",))


@pytest.mark.portable
def test_fp16_is_checked_against_the_fp32_file(exported):
    """fp16 ships: within 0.005 of fp32 on dataset states (measured 1.7e-3 here: a 3x margin), really half precision."""
    result, folder = exported
    fp32 = result.reports["fp32"]
    report = result.reports["fp16"]
    assert report.path == folder / "filter.fp16.onnx"
    assert report.against == f"onnx:{fp32.path}" and report.atol == VARIANT_ATOL["fp16"] == 0.005
    assert set(report.max_abs_err) == {"random", "dataset"}
    assert report.max_abs_err["dataset"] <= 0.005
    props = {p.key: p.value for p in onnx.load(str(report.path)).metadata_props}
    assert props["precision"] == "fp16" and props["dataset_config_hash"] == fp32.spec.dataset_config_hash
    assert SafetyFilter(report.path).spec == fp32.spec
    assert report.size_bytes < fp32.size_bytes
    # the reported error is what the file shows
    inputs = random_inputs(fp32.spec, 64, seed=0)
    ref = _session(fp32.path).run(["u_safe"], inputs)[0]
    err = np.abs(_session(report.path).run(["u_safe"], inputs)[0] - ref).max()
    assert err == pytest.approx(report.max_abs_err["random"], rel=1e-6) and err > 0.0  # really half precision


@pytest.mark.portable
@pytest.mark.parametrize("atol, ships", [(1e-4, False), (0.5, True)])
def test_int8_is_checked_against_the_fp32_file(random_checkpoint, tiny_dataset, tmp_path, monkeypatch, atol, ships):
    """The real int8 converter and checker, with the threshold set far from the random student's int8 error (0.0185 on
    one machine, about 0.05 on another, beside the shipped 0.02): refused at 1e-4 with the reason, written at 0.5 with
    the error the file shows. The gate's own thresholds are held by ``test_a_variant_ships_only_within_its_tolerance``."""
    from export import writer

    monkeypatch.setitem(writer.VARIANT_ATOL, "int8", atol)
    out = tmp_path / "filter.onnx"
    result = export_student(random_checkpoint, out, dataset=tiny_dataset, variants=("int8",))
    path = tmp_path / "filter.int8.onnx"
    if not ships:
        assert "int8" not in result.reports and not path.exists()
        assert f"max |int8 - fp32| on dataset states exceeds {atol:g}" in result.skipped["int8"]
        return
    report = result.reports["int8"]
    assert "int8" not in result.skipped and report.path == path and report.atol == atol
    assert 1e-3 < report.max_abs_err["dataset"] < 0.2  # really quantised, still a filter
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert props["precision"] == "int8" and SafetyFilter(path).spec == result.reports["fp32"].spec
    from export.check import dataset_inputs

    inputs, _ = dataset_inputs(tiny_dataset, result.reports["fp32"].spec, 64, seed=0)
    err = np.abs(_session(path).run(["u_safe"], inputs)[0] - _session(out).run(["u_safe"], inputs)[0]).max()
    assert 1e-3 < err < 0.2


@pytest.mark.parametrize("int8_off, fp16_off, ships", [(0.05, 0.002, {"fp16"}), (0.01, 0.008, {"int8"})])
def test_a_variant_ships_only_within_its_tolerance(random_checkpoint, tiny_dataset, tmp_path, monkeypatch, caplog, int8_off, fp16_off, ships):
    """Variants that are the fp32 file moved by a known offset: int8 ships within 0.02 (not at 0.05, which the old 0.3
    let through), fp16 within 0.005 (not at 0.008). One not written is logged with its error, and an older file at its
    path (from another fp32 file) is removed."""
    import logging

    from export import quantise

    monkeypatch.setattr(quantise, "write_int8", lambda src, out, calibration: offset_copy(src, out, int8_off))
    monkeypatch.setattr(quantise, "write_fp16", lambda src, out: offset_copy(src, out, fp16_off))
    out = tmp_path / "filter.onnx"
    (tmp_path / "filter.int8.onnx").write_bytes(b"an int8 file of an earlier export")
    (tmp_path / "filter.fp16.onnx").write_bytes(b"an fp16 file of an earlier export")
    with caplog.at_level(logging.WARNING, logger="export.writer"):
        result = export_student(random_checkpoint, out, dataset=tiny_dataset, variants=("fp16", "int8"))
    for name, off in (("int8", int8_off), ("fp16", fp16_off)):
        path = tmp_path / f"filter.{name}.onnx"
        if name in ships:
            assert result.reports[name].max_abs_err["dataset"] == pytest.approx(off, rel=1e-3) and path.stat().st_size > 1000
            assert name not in result.skipped
        else:
            assert name not in result.reports and not path.exists()
            assert f"exceeds {dict(int8=0.02, fp16=0.005)[name]:g}" in result.skipped[name] and "older file there was removed" in result.skipped[name]
            assert any(result.skipped[name] in r.getMessage() for r in caplog.records)


def test_int8_needs_a_dataset_and_unknown_variants_fail(random_checkpoint, tmp_path):
    with pytest.raises(ValueError, match="calibrated on dataset states"):
        export_student(random_checkpoint, tmp_path / "f.onnx", variants=("int8",))
    with pytest.raises(ValueError, match="unknown variant"):
        export_student(random_checkpoint, tmp_path / "f.onnx", variants=("bf16",))
    assert list(tmp_path.iterdir()) == []


def test_student_scene_spec(exported, random_checkpoint, tmp_path, monkeypatch, capsys):
    """student:SCENE resolves to the shipped checkpoint of that scene (here one saved to tmp_path); an unshipped
    scene is a clear error. (``test_onnx_filter`` exports a student:SCENE end to end.)"""
    shipped = tmp_path / "pretrained"
    shipped.mkdir()
    shutil.copy(random_checkpoint, shipped / "tinyscene.pt")
    monkeypatch.setattr(checkpoint_module, "PRETRAINED_DIR", shipped)
    report = check_student_onnx(exported[0].reports["fp32"].path, "student:tinyscene")
    assert report.against == "pytorch" and max(report.max_abs_err.values()) <= 1e-4
    assert main(["export", "student:elsewhere", "--out", str(tmp_path / "no.onnx"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "no shipped student for scene 'elsewhere'" in err and "tinyscene" in err
    assert not (tmp_path / "no.onnx").exists()


def test_cli_argument_errors(tmp_path, capsys):
    assert main(["export", "--out", str(tmp_path / "f.onnx")]) == 2
    assert "--untrained" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "absent.pt"), "--out", str(tmp_path / "f.onnx")]) == 2
    assert "no such student checkpoint" in capsys.readouterr().err


def test_exporter_optimiser_logs_only_at_debug(tmp_path, caplog):
    """The onnxscript / onnx_ir passes log ~30 INFO lines per export (`dcbf demo` printed them): shown at DEBUG only."""
    import logging

    from export.writer import filter_spec, write_onnx
    from student_edge.checkpoint import default_meta
    from student_edge.model import default_student

    net = default_student(0)
    spec = filter_spec(default_meta(net.config), net.config)

    def exporter_records():
        return [r for r in caplog.records if r.name.split(".")[0] in ("onnxscript", "onnx_ir") and r.levelno < logging.WARNING]

    loggers = [logging.getLogger(name) for name in ("onnxscript", "onnx_ir")]
    before = [lg.level for lg in loggers]
    try:
        for lg in loggers:
            lg.setLevel(logging.NOTSET)  # as in a fresh process
        with caplog.at_level(logging.INFO):
            write_onnx(net, spec, tmp_path / "info.onnx")
        assert exporter_records() == []
        assert [lg.level for lg in loggers] == [logging.NOTSET] * 2  # restored after the export
        caplog.clear()
        with caplog.at_level(logging.DEBUG):
            write_onnx(net, spec, tmp_path / "debug.onnx")
        assert len(exporter_records()) > 5
    finally:
        for lg, level in zip(loggers, before):
            lg.setLevel(level)


def test_cli_prints_why_a_variant_was_not_written(monkeypatch, capsys, untrained_file):
    """`dcbf export` prints the reason a variant was left out (export_student's ``skipped``)."""
    import export.writer as writer
    from export.writer import ExportResult

    from dataclasses import replace

    report = replace(check_student_onnx(untrained_file), atol=1e-4)
    reason = "filter.int8.onnx not written: max |int8 - fp32| on dataset states exceeds 0.02 (measured: dataset 0.037)"
    monkeypatch.setattr(writer, "export_student", lambda *a, **k: ExportResult({"fp32": report}, {"int8": reason}))
    assert main(["export", "--untrained", "--out", str(untrained_file), "--variants", "int8"]) == 0
    assert reason in capsys.readouterr().out.splitlines()

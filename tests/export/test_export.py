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
from export import OnnxCheckError, check_student_onnx, export_student
from export.check import dataset_inputs, random_inputs
from export.writer import VARIANT_ATOL, _keep_if_checked
from student_edge.checkpoint import load_student
from student_edge.runtime import METADATA_KEYS, SafetyFilter
from teacher_drake.cli import main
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
    assert props["trained"] == "true" and props["schema_version"] == "1" and props["precision"] == "fp32"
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


def test_variants_are_checked_against_the_fp32_file(exported):
    result, folder = exported
    fp32 = result.reports["fp32"]
    for name in ("fp16", "int8"):
        report = result.reports[name]
        assert report.path == folder / f"filter.{name}.onnx"
        assert report.against == f"onnx:{fp32.path}" and report.atol == VARIANT_ATOL[name]
        assert set(report.max_abs_err) == {"random", "dataset"}
        assert max(report.max_abs_err.values()) <= VARIANT_ATOL[name]
        props = {p.key: p.value for p in onnx.load(str(report.path)).metadata_props}
        assert props["precision"] == name and props["dataset_config_hash"] == fp32.spec.dataset_config_hash
        assert SafetyFilter(report.path).spec == fp32.spec
        assert report.size_bytes < fp32.size_bytes
    # the reported error is what the files show
    inputs = random_inputs(fp32.spec, 64, seed=0)
    ref = _session(fp32.path).run(["u_safe"], inputs)[0]
    for name in ("fp16", "int8"):
        err = np.abs(_session(folder / f"filter.{name}.onnx").run(["u_safe"], inputs)[0] - ref).max()
        assert err == pytest.approx(result.reports[name].max_abs_err["random"], rel=1e-6)
    assert result.reports["fp16"].max_abs_err["random"] > 0.0  # really half precision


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

"""`dcbf train`, `dcbf student report` and `dcbf plot boundary` end to end; checkpoint specs and errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dcbf.cli import main
from student_edge.checkpoint import default_meta, load_student, resolve_spec, save_checkpoint, META_KEYS
from student_edge.model import default_student


def test_student_report_json_puts_the_student_beside_its_baselines(blob, capsys):
    ds, run, student, _ = blob
    assert main(["student", "report", str(student), str(ds), "--json", "--boundary-states", "6", "--grid", "7"]) == 0
    rows = {r["filter"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(rows) == {"student", "passthrough", "teacher"}
    held = json.loads((run / "config.json").read_text())["split"]["val_episodes"][0]
    assert rows["student"]["held_out"].startswith(f"the {len(held)} episodes")
    assert rows["student"]["states"] == 24 * len(held)
    assert rows["student"]["mse"] < 0.1 * rows["passthrough"]["mse"]
    assert rows["passthrough"]["boundary_iou"] is not None and rows["student"]["boundary_states"] == 6
    assert main(["student", "report", str(student), str(ds)]) == 0
    assert "| student |" in capsys.readouterr().out


def test_plot_boundary_writes_a_figure(blob, tmp_path):
    ds, _, student, _ = blob
    out = tmp_path / "b.png"
    assert main(["plot", "boundary", str(student), str(ds), "--state", "30", "--out", str(out), "--grid", "31"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", "boundary", str(student), str(ds), "--state", "99999", "--out", str(out)]) == 2


def test_boundary_grids_match_the_student_and_teacher(blob):
    """The figure's arrays: the student's move over the grid is its own output; no CBF row -> infinite margin."""
    from teacher_drake.dataset.store import open_dataset

    from student_edge.plots import boundary_grids

    ds_path, _, student, _ = blob
    net, _ = load_student(student)
    ds = open_dataset(ds_path)
    state = int(np.flatnonzero(~ds.read("visible", slice(None)))[0])  # no blob ("human") in its three frames
    g = boundary_grids(net, ds, state, grid=5)
    assert np.isinf(g["margin"]).all()  # no ray hits and nothing seen: no CBF row
    u = torch.tensor([[g["a"][1], g["omega"][3]]], dtype=torch.float32)
    with torch.no_grad():
        out = net(torch.from_numpy(ds.history_frames([state])), torch.from_numpy(ds.read("speed", [state]))[:, None], u)
    assert g["student_move"][1, 3] == pytest.approx(float(torch.linalg.norm(out - u)), abs=1e-6)


def test_train_cli_errors_exit_2(tmp_path, capsys):
    assert main(["train", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "no such dataset folder" in capsys.readouterr().err
    assert main(["student", "report", "student:nowhere", str(tmp_path)]) == 2
    assert "no shipped student" in capsys.readouterr().err
    assert main(["train", str(tmp_path / "missing"), "--out", str(tmp_path / "o"), "--relabel", "betta=0"]) == 2
    assert "TeacherConfig field" in capsys.readouterr().err


def test_train_cli_init_refuses_another_architecture(blob, tmp_path, capsys):
    ds, _, student, _ = blob
    assert main(["train", str(ds), "--out", str(tmp_path / "o"), "--init", str(student), "--epochs", "1", "--quiet"]) == 2
    assert "model differs" in capsys.readouterr().err and not (tmp_path / "o" / "student.pt").exists()


def test_train_cli_grid_stride_and_edge_loss_reach_the_run(blob, tmp_path):
    """--grid-stride 4 trains the stride-4 candidate of issue 37 (a 20 x 10 last grid at 80 x 40 px), written in the file;
    --no-edge-loss (issue 36's ablation) reaches the run's training config."""
    ds, _, _, _ = blob
    assert main(["train", str(ds), "--out", str(tmp_path / "o"), "--epochs", "1", "--grid-stride", "4", "--no-edge-loss", "--fresh-candidates", "0", "--quiet"]) == 0
    net, meta = load_student(tmp_path / "o" / "student.pt")
    assert net.config.grid_stride == 4 and meta["model_config"]["grid_stride"] == 4
    assert json.loads((tmp_path / "o" / "config.json").read_text())["train"]["edge_loss"] is False


def test_checkpoint_round_trip_and_foreign_files(tmp_path):
    net = default_student(4)
    meta = default_meta()
    path = save_checkpoint(tmp_path / "s.pt", net, model_config=net.config, dataset_meta={k: meta[k] for k in META_KEYS})
    loaded, m = load_student(path)
    assert not m["trained"] and m["model_config"] == net.config.to_dict() and m["fov_deg"] == pytest.approx(110.0)
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), loaded.state_dict().values()))
    assert not loaded.training
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a student checkpoint"):
        load_student(tmp_path / "junk.pt")
    with pytest.raises(ValueError, match="lacks"):
        save_checkpoint(tmp_path / "x.pt", net, model_config=net.config, dataset_meta={})
    assert resolve_spec("some/file.pt").name == "file.pt"


def test_ship_writes_the_student_and_its_report(blob, tmp_path):
    from student_edge.report import ship

    ds, run, student, config = blob
    pt, js = ship(run, "blob", ds, boundary_states=4, folder=tmp_path)
    summary = json.loads(js.read_text())
    assert set(summary["held_out"]) == {"student", "passthrough", "teacher"}
    assert summary["epochs"] == config.epochs and summary["train_states"] > 0 and summary["wall_s"] > 0
    assert summary["held_out"]["student"]["mse"] < summary["held_out"]["passthrough"]["mse"]
    _, meta = load_student(pt)
    assert meta["trained"] and summary["file_bytes"] == pt.stat().st_size


def test_held_out_rows_follow_the_trials_when_the_dataset_was_collected_again(blob, tmp_path, monkeypatch):
    """A dataset collected again (another config hash) at the training path: the held-out episodes are the ones on
    the trials training held out, never the whole dataset (which would score the student on its training data)."""
    import json
    import shutil

    from student_synthetic import FAST_EVAL, TINY_MODEL

    from student_edge.report import held_out_rows
    from student_edge.train import TrainConfig, train
    from teacher_drake.dataset.store import config_hash, open_dataset

    ds_path, _, student, _ = blob
    monkeypatch.chdir(tmp_path)
    shutil.copytree(ds_path, tmp_path / "data")
    run = train(["data"], tmp_path / "run", TrainConfig(epochs=1, batch_states=16, val_fraction=0.2, model=TINY_MODEL, eval=FAST_EVAL, threads=1), quiet=True)
    _, meta = load_student(run)
    trained_val = meta["val_episodes"][0]
    meta_file = tmp_path / "data" / "dataset.json"
    recollected = json.loads(meta_file.read_text())
    recollected["config"]["collect"] = {**recollected["config"].get("collect", {}), "note": "collected again"}
    recollected["config_hash"] = config_hash(recollected["config"])
    meta_file.write_text(json.dumps(recollected))
    ds = open_dataset("data")
    assert ds.config_hash not in meta["dataset_config_hashes"]
    rows, how = held_out_rows(meta, ds)
    expected = np.concatenate([np.arange(ds.episode_slice(e).start, ds.episode_slice(e).stop) for e in trained_val])
    assert np.array_equal(rows, expected) and rows.size < ds.n_transitions and "collected again" in how
    # another folder of unknown provenance is scored whole, and says so
    shutil.copytree(tmp_path / "data", tmp_path / "other")
    rows, how = held_out_rows(meta, open_dataset("other"))
    assert rows.size == ds.n_transitions and "not trained on this dataset" in how

"""Fixtures of the export tests: a tiny dataset in the store layout, a student with random weights saved as a
checkpoint of that dataset, its checked export (with fp16 and int8 variants) and an ``--untrained`` export."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from student_edge.checkpoint import dataset_meta_of, save_checkpoint
from student_edge.model import StudentConfig, StudentNet

H, W, STRIDE, N_RAYS = 40, 80, 3, 8
"""The default camera size and history stride, so the checkpoint matches the default world."""


def _frames(rng: np.random.Generator, n: int) -> np.ndarray:
    """Image-like uint8 frames: a vertical gradient (floor/wall) with a few coloured boxes that drift."""
    rows = np.linspace(60, 200, H)[:, None, None]
    base = np.broadcast_to(rows, (H, W, 3)).astype(np.float64)
    out = np.empty((n, H, W, 3), np.uint8)
    boxes = [(rng.integers(0, H - 12), rng.integers(0, W - 16), rng.integers(0, 256, 3)) for _ in range(3)]
    for k in range(n):
        img = base + rng.normal(0.0, 4.0, (H, W, 3))
        for r, c, colour in boxes:
            c = (c + 2 * k) % (W - 16)
            img[r : r + 12, c : c + 16] = colour
        out[k] = np.clip(img, 0, 255).astype(np.uint8)
    return out


def write_tiny_dataset(root, *, episodes: int = 2, steps: int = 12, seed: int = 0):
    """A dataset folder written through the store's writer (the labels are not used by the export tests)."""
    from teacher_drake.dataset.store import DatasetWriter, EpisodeData

    rng = np.random.default_rng(seed)
    meta = {
        "package_version": "0.1.0",
        "config": {"collect": {"scene": "tiny-export-test", "episodes": episodes, "seed": seed}},
        "image_height": H,
        "image_width": W,
        "history_stride": STRIDE,
        "control_period_s": 0.1,
        "a_min": -2.0,
        "a_max": 1.0,
        "omega_max": 1.5,
        "v_max": 1.0,
        "fov_deg": 110.0,
        "n_rays": N_RAYS,
        "nominals": ["expert"],
        "rollouts": ["nominal", "teacher"],
        "outcomes": ["success", "S", "D", "TO"],
    }
    writer = DatasetWriter.open(root, meta)
    k = np.arange(steps)
    for e in range(episodes):
        u_nom = np.stack([rng.uniform(-2.0, 1.0, steps), rng.uniform(-1.5, 1.5, steps)], axis=1).astype(np.float32)
        arrays = {
            "frames": _frames(rng, steps),
            "history": np.stack([np.maximum(k - 2 * STRIDE, 0), np.maximum(k - STRIDE, 0), k], axis=1),
            "speed": rng.uniform(0.0, 1.0, steps).astype(np.float32),
            "u_nom": u_nom,
            "u_safe": u_nom,
            "u_exec": u_nom,
            "feasible": np.ones(steps, bool),
            "intervened": np.zeros(steps, bool),
            "visible": np.zeros(steps, bool),
            "x": np.zeros((steps, 4)),
            "ray_ranges": np.full((steps, N_RAYS), np.inf, np.float32),
            "human_track": np.zeros((steps, 1, 4, 2)),
            "human_visible": np.zeros((steps, 1, 3), bool),
            "human_radius": np.full((steps, 1), 0.3, np.float32),
            "human_box": np.full((steps, 1, 4), np.nan, np.float32),
        }
        writer.append_episode(EpisodeData(arrays, nominal=0, rollout=0, trial_seed=1_000_000 + e, trial_index=e, outcome=3))
    return root


def random_student(seed: int = 0, head: str = "mlp") -> StudentNet:
    """A default-architecture student with every weight random (the untrained one is the pass-through filter),
    scaled so that commands depend on the frames but mostly stay inside the action box (the safe-set head's
    half-planes then cut the box)."""
    net = StudentNet(StudentConfig(head=head))
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in net.named_parameters():
            fan_in = p[0].numel() if p.ndim > 1 else 4
            p.copy_(torch.randn(p.shape, generator=gen) * (1.0 / fan_in) ** 0.5)
        (net.mlp if head == "mlp" else net.set_head)[-1].weight.mul_(0.3)
    return net.eval()


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("dataset") / "tiny")


@pytest.fixture(scope="session")
def random_checkpoint(tmp_path_factory, tiny_dataset):
    from teacher_drake.dataset.store import open_dataset

    ds = open_dataset(tiny_dataset)
    net = random_student(0)
    path = tmp_path_factory.mktemp("ckpt") / "random.pt"
    return save_checkpoint(path, net, model_config=net.config, dataset_meta=dataset_meta_of(ds.meta, config_hash=ds.config_hash), report={"purpose": "export tests: random weights"})


@pytest.fixture(scope="session")
def random_safe_set_checkpoint(tmp_path_factory, tiny_dataset):
    """A default-architecture safe-set student with random weights (its half-planes cut the box), as a checkpoint."""
    from teacher_drake.dataset.store import open_dataset

    ds = open_dataset(tiny_dataset)
    net = random_student(0, head="safe-set")
    path = tmp_path_factory.mktemp("ckpt-safe") / "random-safe-set.pt"
    return save_checkpoint(path, net, model_config=net.config, dataset_meta=dataset_meta_of(ds.meta, config_hash=ds.config_hash), report={"purpose": "export tests: random weights"})


@pytest.fixture(scope="session")
def exported(tmp_path_factory, random_checkpoint, tiny_dataset):
    """export_student of the random checkpoint with its fp16 variant: (ExportResult, folder). (int8's verdict depends on
    where its quantisation error lands, which moves by machine: ``test_export`` sets its threshold far from it.)"""
    from export import export_student

    folder = tmp_path_factory.mktemp("export")
    return export_student(random_checkpoint, folder / "filter.onnx", dataset=tiny_dataset, variants=("fp16",)), folder


@pytest.fixture(scope="session")
def untrained_file(tmp_path_factory):
    """`dcbf export --untrained` through the CLI."""
    from dcbf.cli import main

    out = tmp_path_factory.mktemp("untrained") / "untrained.onnx"
    assert main(["export", "--untrained", "--out", str(out), "--quiet"]) == 0
    return out

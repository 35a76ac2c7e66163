"""``TrainConfig.compile``: the training step through ``torch.compile`` of the frame encoder computes what the eager
step computes, keeps the checkpoint's keys, and refuses clearly where no C++ compiler exists."""

from __future__ import annotations

import shutil

import pytest
import torch
from student_synthetic import write_blob_dataset

from student_edge.model import StudentConfig, StudentNet
from student_edge.train import TrainConfig, TrainStep, train

HAS_CXX = any(shutil.which(cc) for cc in ("g++", "clang++", "c++"))


def _batch(cfg: StudentConfig, states: int = 6, k: int = 3):
    g = torch.Generator().manual_seed(0)
    frames = torch.randint(0, 256, (states, 3, cfg.image_height, cfg.image_width, 3), dtype=torch.uint8, generator=g)
    speed = torch.rand(states, 1, generator=g)
    u = torch.rand(states * k, 2, generator=g) * 2 - 1
    sample_state = torch.arange(states).repeat_interleave(k)
    now = torch.arange(states) + 2
    frame_key = torch.stack([now - 2, now - 1, now], dim=1)  # consecutive states share frames
    return frames, speed, u, sample_state, frame_key


def test_encode_shared_encodes_with_the_encoder_it_is_given():
    net = StudentNet(StudentConfig())
    frames, _, _, _, keys = _batch(net.config)
    seen = []

    def encoder(x):
        seen.append(x.shape[0])
        return torch.zeros(x.shape[0], net.config.feature_dim)

    assert torch.count_nonzero(net.encode_shared(frames, keys, encoder=encoder)) == 0
    assert seen == [int(torch.unique(keys).numel())]  # each distinct frame once


def test_a_compiled_step_keeps_the_networks_state_dict_keys():
    net = StudentNet(StudentConfig())
    step = TrainStep(net, compile=True)  # torch.compile is lazy: nothing is compiled before the first call
    assert isinstance(step.encoder, torch._dynamo.eval_frame.OptimizedModule)
    assert set(step.state_dict()) == {f"net.{k}" for k in net.state_dict()}
    assert TrainStep(net).encoder is net.encoder


@pytest.mark.skipif(not HAS_CXX, reason="torch.compile's CPU backend needs a C++ compiler")
def test_the_compiled_step_gives_the_eager_outputs_and_gradients():
    torch.manual_seed(0)
    net = StudentNet(StudentConfig(grid_stride=4))
    for p in net.parameters():  # conv2 starts at zero (identity blocks): give every layer a gradient to compare
        p.data.add_(0.05 * torch.randn_like(p))
    batch = _batch(net.config)
    results = []
    for compile in (False, True):
        net.zero_grad()
        u_out, logits, _, _ = TrainStep(net, compile=compile)(*batch)
        (u_out.square().sum() + logits.sum()).backward()
        results.append((u_out.detach(), logits.detach(), [p.grad.clone() for p in net.encoder.parameters()]))
    (u0, l0, g0), (u1, l1, g1) = results
    torch.testing.assert_close(u1, u0, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(l1, l0, rtol=1e-4, atol=1e-5)
    for a, b in zip(g1, g0):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-5)


def test_compile_without_a_cxx_compiler_is_a_clear_error(tmp_path, monkeypatch):
    data = write_blob_dataset(tmp_path / "data", n_episodes=2)
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(ValueError, match="C\\+\\+ compiler"):
        train([data], tmp_path / "run", TrainConfig(epochs=1, compile=True))
    assert not (tmp_path / "run").exists()  # refused before anything is written

"""Training's input pipeline: batches made ahead on a thread (``student_edge.prefetch``) and frames held in memory
(``data.FrameCache``) change nothing a run computes, only when it is computed."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import torch
from student_synthetic import FAST_EVAL, TINY_MODEL, write_wall_dataset

from student_edge import data as sdata
from student_edge.checkpoint import read_checkpoint
from student_edge.prefetch import Prefetch
from student_edge.train import TrainConfig, open_datasets, train


@pytest.mark.parametrize("depth", [0, 1, 3])
def test_prefetch_hands_over_every_item_in_order(depth):
    with Prefetch(iter(range(50)), depth=depth) as ahead:
        assert list(ahead) == list(range(50))


def test_prefetch_makes_items_on_another_thread_and_depth_0_in_line():
    def threads():
        for _ in range(3):
            yield threading.get_ident()

    with Prefetch(threads(), depth=2) as ahead:
        made_on = set(ahead)
    assert len(made_on) == 1 and threading.get_ident() not in made_on  # one producer, not this thread
    with Prefetch(threads(), depth=0) as inline:
        assert set(inline) == {threading.get_ident()}


def test_prefetch_raises_the_producers_error_where_it_happened():
    def items():
        yield 1
        yield 2
        raise KeyError("store chunk missing")

    got = []
    with pytest.raises(KeyError, match="store chunk missing"), Prefetch(items(), depth=2) as ahead:
        for item in ahead:
            got.append(item)
    assert got == [1, 2]


def test_prefetch_closed_early_stops_its_producer_within_depth_items():
    made = []

    def items():
        for i in range(10_000):
            made.append(i)
            yield i

    ahead = Prefetch(items(), depth=2)
    for i, item in enumerate(ahead):
        if i == 4:
            break
    closing = threading.Thread(target=ahead.close, daemon=True)
    closing.start()
    closing.join(timeout=10.0)
    assert not closing.is_alive() and not any(t.name == "prefetch" and t.is_alive() for t in threading.enumerate())
    assert len(made) <= 5 + 2 + 1  # the consumed, the queue's, the one in hand


def test_prefetch_refuses_a_negative_depth():
    with pytest.raises(ValueError, match="depth"):
        Prefetch(iter(()), depth=-1)


def test_the_frame_cache_gives_the_stores_frames_and_keeps_to_its_budget(tmp_path):
    folder = write_wall_dataset(tmp_path / "wall", n_episodes=4, steps=12, seed=3)
    ds = open_datasets([folder])[0]
    rows = np.random.default_rng(0).integers(0, ds.n_transitions, 40)
    cached = sdata.FrameCache(ds)
    np.testing.assert_array_equal(cached.history_frames(rows), ds.history_frames(rows))
    assert cached.n_transitions == ds.n_transitions and cached.config_hash == ds.config_hash  # the rest is the dataset's
    size_mb = sdata.frame_bytes(ds) / 2**20
    held = sdata.frame_cache([ds, ds], budget_mb=1.5 * size_mb)
    assert isinstance(held[0], sdata.FrameCache) and held[1] is ds  # the second does not fit beside the first
    assert all(d is ds for d in sdata.frame_cache([ds], budget_mb=0))


def test_prefetch_and_the_frame_cache_give_the_weights_of_the_plain_loop(tmp_path):
    """Fresh candidates are drawn per batch on the producer thread: the same draws, in the same order, as in line."""
    folder = write_wall_dataset(tmp_path / "wall", n_episodes=6, steps=12, seed=5)
    base = dict(epochs=2, batch_states=4, block_rows=4, buffer_blocks=2, run_states=2, model=TINY_MODEL, eval=FAST_EVAL, threads=1,
                val_fraction=0.3, val_subsample=6, patience=0, fresh_candidates=3, aux_weight=0.5)
    train([folder], tmp_path / "plain", TrainConfig(**base, prefetch=0, frame_cache_mb=0), quiet=True)
    train([folder], tmp_path / "ahead", TrainConfig(**base, prefetch=2), quiet=True)
    a, b = (read_checkpoint(tmp_path / f / "last.pt")["state_dict"] for f in ("plain", "ahead"))
    for k in a:
        assert torch.equal(a[k], b[k]), k

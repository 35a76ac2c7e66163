"""Student tests run torch on one thread: tiny tensors gain nothing from more, and a shared machine loses a lot."""

import pytest
import torch
from student_synthetic import FAST_EVAL, PUBLISHED, TINY_MODEL, write_blob_dataset

from student_edge.train import TrainConfig, train

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def blob(tmp_path_factory):
    """A blob dataset and a student trained on it (20 epochs, ~10 s), shared by the training and CLI tests."""
    root = tmp_path_factory.mktemp("blob")
    ds = write_blob_dataset(root / "data", n_episodes=10, steps=24, n_aug=3, seed=0)
    # As published: the stored labels (the blob rule is not what its empty teacher rows give, so no fresh candidates)
    # and every sample weighed alike (braking is half of the blob states, not rare); all 20 epochs (no stopping rule).
    config = TrainConfig(epochs=20, patience=0, batch_states=16, lr=3e-3, val_fraction=0.2, model=TINY_MODEL, eval=FAST_EVAL, threads=1, **PUBLISHED)
    student = train([ds], root / "run", config, quiet=True)
    return ds, root / "run", student, config



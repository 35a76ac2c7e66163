"""The Ray session that collection and evaluation run their episode workers in."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """torch runs one intra-op thread for the duration of the block (an episode), and its earlier count after.

    An episode's networks (the IL policy, the student) run batches of one per control step, where a second
    thread only adds hand-over: the IL policy's forward took 2.0 ms on two threads against 0.8 ms on one
    (2-core machine under load). Parallelism is one episode worker per core; Ray's workers start with one
    thread already (OMP_NUM_THREADS=1), a worker running in the caller's process would take torch's default."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@contextlib.contextmanager
def ray_session(workers: int, address: str | None = None) -> Iterator[None]:
    """Ray for the duration of the block: joined at ``address`` (a user's cluster, ``ray.init(address=...)``),
    else started locally with ``workers`` CPUs; a session that is already running is used as it is and left up.
    Only a session started here is shut down at the end."""
    import ray

    started = not ray.is_initialized()
    if started:
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
        else:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
    try:
        yield
    finally:
        if started:
            ray.shutdown()

"""The Ray session that collection and evaluation run their episode workers in."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator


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

"""Items of an iterator made ahead on a background thread, handed over in order.

Training's batches (frames decompressed from the store, the per-batch targets labelled by the batched QP, the tensors)
are made by NumPy, zarr and the QP, which release the GIL for their heavy parts, while the training step runs in
torch's threads, which release it too: a thread that makes batch k + 1 while batch k trains fills the time the
step would otherwise wait for its data (a fifth of a lobby epoch here). One producer thread keeps the items' order
and every random draw they make, so a run is the same with or without it.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import Generic, TypeVar

T = TypeVar("T")

_DONE = object()


class Prefetch(Generic[T]):
    """Iterate ``items`` on one background thread, at most ``depth`` items ahead of the consumer.

    An exception raised by ``items`` is raised again in the consumer, at the position where it happened. ``close``
    (or leaving the ``with`` block) stops the producer at its next item, and the consumer may stop early. With
    ``depth`` 0 the items are made in line, in the consumer's thread (no thread at all).
    """

    def __init__(self, items: Iterable[T], depth: int = 2):
        if not (isinstance(depth, int) and depth >= 0):
            raise ValueError(f"Prefetch depth must be an integer >= 0, got {depth!r}")
        self._items = iter(items)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if depth:
            self._queue: queue.Queue = queue.Queue(maxsize=depth)
            self._thread = threading.Thread(target=self._produce, name="prefetch", daemon=True)
            self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _produce(self) -> None:
        try:
            for item in self._items:
                if not self._put((item, None)):
                    return
        except BaseException as error:  # handed to the consumer, raised there
            self._put((_DONE, error))
            return
        self._put((_DONE, None))

    def __iter__(self) -> Iterator[T]:
        if self._thread is None:
            yield from self._items
            return
        while True:
            item, error = self._queue.get()
            if error is not None:
                raise error
            if item is _DONE:
                return
            yield item

    def close(self) -> None:
        """Stop the producer (it finishes the item it is making) and wait for it."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def __enter__(self) -> Prefetch[T]:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

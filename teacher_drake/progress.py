"""Progress reporting for long jobs.

On a terminal a tqdm bar; elsewhere (CI, logs piped to a file) plain log lines at
every tenth of the way, so a log still shows how far a job got.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")
_log = logging.getLogger("dcbf.progress")


def progress(iterable: Iterable[T], *, total: int | None = None, desc: str = "", quiet: bool = False, initial: int = 0) -> Iterator[T]:
    """Yield from ``iterable`` while reporting progress on stderr.

    Args:
        iterable: the work items.
        total: number of items, when ``iterable`` has no ``len``.
        desc: short label for the bar or log line.
        quiet: report nothing.
        initial: items already done before ``iterable`` starts (a resumed job): the count starts there, so
            ``total`` stays the whole job's.
    """
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    if quiet:
        yield from iterable
        return
    if sys.stderr.isatty():
        yield from tqdm(iterable, total=total, initial=initial, desc=desc, dynamic_ncols=True, leave=False)
        return
    yield from _logged(iterable, total, desc, initial)


def _logged(iterable: Iterable[T], total: int | None, desc: str, initial: int) -> Iterator[T]:
    start = time.perf_counter()
    count = initial
    next_report = _next_tenth(0.1, count, total)
    for item in iterable:
        yield item
        count += 1
        if total and count / total >= next_report - 1e-12:
            elapsed = time.perf_counter() - start
            _log.info("%s: %d/%d (%.0f%%) in %.1f s", desc, count, total, 100.0 * count / total, elapsed)
            next_report = _next_tenth(next_report, count, total)
    if not total:
        _log.info("%s: %d done in %.1f s", desc, count, time.perf_counter() - start)


def _next_tenth(next_report: float, count: int, total: int | None) -> float:
    """The first tenth of the way from ``next_report`` on that ``count`` of ``total`` has not reached."""
    while total and count / total >= next_report - 1e-12:
        next_report += 0.1
    return next_report

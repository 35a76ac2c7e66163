"""Confidence intervals for closed-loop rates: the 95 % Wilson score interval beside every SR, CFR and outcome share.

A rate from n trials (SR, CFR, S, D, TO) is a binomial proportion; at 10 trials per cell its 95 %
interval is about +-25 points, at 100 about +-9, so a table that prints the rate alone hides
whether two rows differ at all. The Wilson score interval (Wilson, 1927) keeps its coverage
near 95 % at small n and at 0 and n successes, where the normal (Wald) interval collapses to a
point; it is what ``dcbf eval`` and the benchmark tables report.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

Z_95 = 1.959963984540054
"""The two-sided 95 % standard-normal quantile, Phi^-1(0.975)."""

RATE_KEYS = ("SR", "CFR", "S", "D", "TO")
"""Metrics of ``closed_loop.METRIC_KEYS`` that are shares of trials, so carry a Wilson interval."""


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval (lower, upper) for ``successes`` out of ``n`` trials, as fractions in [0, 1].

    centre = (p + z^2 / 2n) / (1 + z^2 / n), half width = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2),
    with p = successes / n. The ends at 0 and n successes are exact (0 and 1), not rounded.

    Raises:
        ValueError: n < 1, successes outside [0, n], or z <= 0.
    """
    if isinstance(successes, bool) or isinstance(n, bool) or int(successes) != successes or int(n) != n:
        raise ValueError(f"wilson_interval needs integer counts, got {successes!r} of {n!r}")
    if n < 1:
        raise ValueError(f"wilson_interval needs n >= 1 trials, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: successes {successes} outside [0, {n}]")
    if not z > 0.0:
        raise ValueError(f"wilson_interval: z must be > 0, got {z}")
    p = successes / n
    z2 = z * z
    denominator = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1.0 - p) / n + z2 / (4 * n * n))
    lower = 0.0 if successes == 0 else max(0.0, centre - half)
    upper = 1.0 if successes == n else min(1.0, centre + half)
    return lower, upper


def rate_intervals(metrics: dict[str, float], n: int) -> dict[str, tuple[float, float]]:
    """The Wilson 95 % interval of every ``RATE_KEYS`` entry of ``metrics`` (fractions of ``n`` trials).

    A rate is turned back into its count (rate * n, rounded); a value that is no count of n trials
    (off by more than 1e-6 of a trial) is an error, not a silent rounding.
    """
    out = {}
    for key in RATE_KEYS:
        if key not in metrics:
            continue
        count = float(metrics[key]) * n
        k = round(count)
        if abs(count - k) > 1e-6:
            raise ValueError(f"{key} = {metrics[key]} is not a count out of {n} trials")
        out[key] = wilson_interval(int(k), n)
    return out


def pooled_interval(cells: Iterable[tuple[float, int]]) -> tuple[float, float]:
    """The Wilson 95 % interval of a rate pooled over cells, each given as (rate, trials).

    Over cells with the same trial count the mean rate is the pooled rate, so this is the interval
    of a table's mean over cells. A rate that is no count of its trials is an error.
    """
    cells = list(cells)
    successes = 0
    for rate, n in cells:
        count = float(rate) * n
        if abs(count - round(count)) > 1e-6:
            raise ValueError(f"rate {rate} is not a count out of {n} trials")
        successes += round(count)
    return wilson_interval(successes, sum(n for _, n in cells))


def format_rate(rate: float, interval: tuple[float, float]) -> str:
    """A rate and its interval in percent for a markdown cell: '50.0 [23.7, 76.3]'."""
    return f"{100 * rate:.1f} [{100 * interval[0]:.1f}, {100 * interval[1]:.1f}]"

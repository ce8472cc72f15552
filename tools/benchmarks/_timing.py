"""Shared timing helpers for the benchmark sections: medians of repeated runs, with their spread.

Every figure is measured side by side with its anchor in the same process and run, because these machines
are shared and noisy: ratios mean more than absolute numbers. Where several rows compete, time them
interleaved (:func:`interleaved`): blocks of each in turn, so that a load spike hits every row alike.

Seconds throughout (perf_counter); a rate row keeps seconds per cycle in its Stat and says ``unit="Hz"``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass
class Stat:
    """Seconds per call: the median over repeats, and the 10th and 90th percentiles as the spread.

    ``repeats`` is the number of samples (0 for a computed figure, see :func:`fixed`), ``number`` the calls
    each sample averaged over.
    """

    median: float
    p10: float
    p90: float
    repeats: int
    number: int

    @property
    def computed(self) -> bool:
        """True for a figure computed rather than measured (a wire-time floor)."""
        return self.repeats <= 1 and self.p10 == self.p90 == self.median


def percentile(samples: Iterable[float], p: float) -> float:
    """The ``p``-th percentile (0..100) of ``samples``, linear between the closest ranks (numpy's default)."""
    ordered = sorted(samples)
    if not ordered:
        raise ValueError("percentile of no samples")
    if not 0.0 <= p <= 100.0:
        raise ValueError(f"percentile must be within 0..100, got {p!r}")
    rank = (len(ordered) - 1) * p / 100.0
    lo = int(rank)
    hi = min(lo + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (rank - lo)


def stat_of(samples: Iterable[float], *, number: int = 1) -> Stat:
    """The Stat of samples already in seconds per call (each the mean of ``number`` calls)."""
    ordered = sorted(samples)
    if not ordered:
        raise ValueError("no samples")
    return Stat(statistics.median(ordered), percentile(ordered, 10), percentile(ordered, 90), len(ordered), number)


def fixed(seconds: float) -> Stat:
    """A computed figure (no spread): a wire-time floor, say."""
    return Stat(seconds, seconds, seconds, 0, 0)


def measure(fn: Callable[[], Any], *, number: int = 1000, repeat: int = 15, warmup: int = 1) -> Stat:
    """Time ``fn`` ``number`` times per repeat, ``repeat`` times; return seconds per call."""
    for _ in range(warmup):
        for _ in range(max(1, number // 10)):
            fn()
    return stat_of((_block(fn, number) for _ in range(repeat)), number=number)


def interleaved(
    fns: Mapping[str, Callable[[], Any]], *, number: int = 1, repeat: int = 9, warmup: int = 1
) -> dict[str, Stat]:
    """Seconds per call of each function, timed in blocks of ``number`` calls, the blocks of all functions
    alternating ``repeat`` times (after ``warmup`` blocks of a tenth of ``number`` each)."""
    for fn in fns.values():
        for _ in range(warmup):
            _block(fn, max(1, number // 10))
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            samples[name].append(_block(fn, number))
    return {name: stat_of(s, number=number) for name, s in samples.items()}


def _block(fn: Callable[[], Any], number: int) -> float:
    t0 = time.perf_counter()
    for _ in range(number):
        fn()
    return (time.perf_counter() - t0) / number


@dataclass
class Row:
    """One line of the report. ``anchor`` names the row this one is compared with (same section)."""

    section: str
    name: str
    stat: Stat
    unit: str = "s"  # "s" per call; "Hz" for rates where stat holds seconds per cycle; else the stat in that unit
    anchor: str | None = None
    note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

"""Interleaved timing: every entry takes its turn within each repeat (A B C A B C ...).

This 2-core machine is shared, and its speed changes by up to 2x within
minutes.  Timing the entries in turns, inside each repeat, lets a slow spell
hit all of them alike, so the ratios between entries measured in one run stay
meaningful even when the absolute figures move.  Every figure is a median.
"""
from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field
from typing import Callable

MIN_REPEATS = 5
#: The clock of every timing (nanoseconds): wall time by default, what a control loop sees.
#: ``bench/run.py --clock cpu`` swaps in this process's CPU time, which other jobs on a shared
#: machine barely move (but which misses time FCL's worker threads spend blocked).
CLOCKS = {"wall": time.perf_counter_ns, "cpu": time.process_time_ns}
clock_name = "wall"


@dataclass
class Timed:
    """The per-unit times (one per repeat) of one entry, and their median.

    ``unit`` is what one sample is divided by (a tick, a step), so ``median``
    is seconds per unit.
    """

    samples: list[float] = field(default_factory=list)

    @property
    def median(self) -> float:
        return statistics.median(self.samples)

    @property
    def spread(self) -> tuple[float, float]:
        """The lower and upper quartile (a hint of how noisy the entry was)."""
        if len(self.samples) < 4:
            return min(self.samples), max(self.samples)
        q = statistics.quantiles(self.samples, n=4)
        return q[0], q[2]


def interleaved(fns: dict[str, Callable[[int], object]], units: dict[str, int], repeats: int,
                warm: dict[str, int] | None = None,
                clock: Callable[[], int] | None = None) -> dict[str, Timed]:
    """Time ``fn(units[name])`` for every entry, ``repeats`` times, in turns.

    Parameters
    ----------
    fns : dict of name -> callable(n)
        Each callable runs ``n`` units of its work (ticks, steps).
    units : dict of name -> int
        How many units one timed call runs.
    repeats : int
        Rounds; at least :data:`MIN_REPEATS`.
    warm : dict of name -> int, optional
        Units run once before timing (compilation, caches); default
        ``min(units, 100)``.
    clock : callable returning nanoseconds, optional
        Injected in tests; default ``CLOCKS[clock_name]``.

    Returns
    -------
    dict of name -> Timed
        Seconds per unit, one sample per repeat.
    """
    if repeats < MIN_REPEATS:
        raise ValueError(f"repeats must be >= {MIN_REPEATS}, got {repeats}")
    missing = set(fns) - set(units)
    if missing:
        raise ValueError(f"units: no count for {sorted(missing)}")
    clock = clock or CLOCKS[clock_name]
    for name, fn in fns.items():
        fn((warm or {}).get(name, min(units[name], 100)))
    out = {name: Timed() for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            n = units[name]
            t0 = clock()
            fn(n)
            out[name].samples.append((clock() - t0) * 1e-9 / n)
    return out

"""Section 3: simulation steps per second, learner included, for each trial engine.

``rtcldl.sim.trial.trial(track, mode="learn", steps=N, engine=...)`` timed
whole (world and learner built, the loop, the result assembled), median over
repeats, the engines in turns.  ``kinematic`` is the pymunk world stepped
from Python; ``njit`` is the whole-episode kernel (the plant, the sensors,
the filter bank, the learner and the metrics in one numba function) once it
exists; until then its row says it is pending.

When ``bench/episode.py`` (the episode kernel's own bench) is there, its
breakdown of an njit trial on a prebuilt world (``measure``: the episode, the
same without a learner, the compiled loop alone, the noise draw, the metrics)
is added as a second table: where an njit step's time goes.
"""
from __future__ import annotations

import statistics
import time

from ._timing import MIN_REPEATS, Timed
from .sizes import Sizes
from .table import Table

ENGINES = ("kinematic", "njit")
TRACK = "wavy"
WHAT = {"kinematic": "pymunk kinematic world + raster sensors (numba) + learner.step, from Python",
        "njit": "whole-episode kernel: plant, sensors with noise, filter bank, learner, metrics in one njit call"}


def _probe(engine: str) -> str | None:
    """None if ``trial`` runs with ``engine``; else why not (and warm its compiled code)."""
    from rtcldl.sim.trial import trial

    try:
        trial(TRACK, mode="learn", steps=20, engine=engine, seed=0)
    except ValueError as exc:
        if "engine" in str(exc):
            return f"pending (engine {engine} absent)"
        raise
    return None


def run(sizes: Sizes, clock=time.perf_counter) -> tuple[Table, dict]:
    from rtcldl.sim.trial import trial

    repeats = max(sizes.sim_repeats, MIN_REPEATS)
    absent = {e: _probe(e) for e in ENGINES}
    live = [e for e in ENGINES if absent[e] is None]
    total = {e: Timed() for e in live}
    loop = {e: Timed() for e in live}
    steps_run = {e: [] for e in live}
    for r in range(repeats):
        for e in live:  # in turns, so a slow spell of the machine hits both
            t0 = clock()
            res = trial(TRACK, mode="learn", steps=sizes.sim_steps, engine=e, seed=r)
            dt = clock() - t0
            n = res.steps_run
            steps_run[e].append(n)
            total[e].samples.append(dt / n)
            loop[e].samples.append(res.wall_time_s / n if res.wall_time_s > 0 else dt / n)
    tab = Table("Simulation throughput (one trial, learner included, one core)",
                ["engine", "steps/s (whole trial call)", "steps/s (loop only)", "µs per step",
                 "s per trial outside the loop", "what runs"])
    data = {}
    for e in ENGINES:
        if e in live:
            n = statistics.median(steps_run[e])
            outside = (total[e].median - loop[e].median) * n  # building world + learner, the result
            tab.add(e, 1 / total[e].median, 1 / loop[e].median, total[e].median * 1e6, outside, WHAT[e])
            data[e] = {"steps_per_s": 1 / total[e].median, "loop_steps_per_s": 1 / loop[e].median,
                       "us_per_step": total[e].median * 1e6, "outside_loop_s": outside,
                       "steps_run": steps_run[e]}
        else:
            tab.add(e, None, None, None, None, absent[e])
            data[e] = {"absent": absent[e]}
    tab.notes.append(f"`trial('{TRACK}', mode='learn', steps={sizes.sim_steps}, engine=..., seed=r)` "
                     f"for seeds r = 0..{repeats - 1}, engines in turns; medians. \"Loop only\" is the "
                     f"trial's own `wall_time_s` (without building the world and the result).")
    return tab, data


def episode_parts(sizes: Sizes) -> tuple[Table, dict] | None:
    """``bench/episode.py``'s breakdown of an njit trial, if that module and the engine exist."""
    try:
        from . import episode
    except ImportError:
        return None
    r = episode.measure(steps=sizes.sim_steps, repeats=max(sizes.sim_repeats, MIN_REPEATS))
    wall = r.get("wall_steps_per_s", r.get("steps_per_s", {}))
    cpu = r.get("cpu_steps_per_s", {})
    tab = Table("Where an njit simulation step goes (prebuilt world, `bench/episode.py`)",
                ["part", "steps/s (wall)", "steps/s (CPU time)", "µs per step (CPU time)"])
    labels = {"njit": "run_episode with the learner (the whole trial in the kernel, metrics included)",
              "pymunk": "run_trial on the pymunk kinematic world (same world, same learner)",
              "reflex": "run_episode without a learner (plant + sensors + noise)",
              "learner": "the learner's batch kernel alone on the trial's own inputs",
              "kernel": "the compiled loop alone"}
    for k, label in labels.items():
        if k in wall or k in cpu:
            c = cpu.get(k)
            tab.add(label, wall.get(k), c, 1e6 / c if c else None)
    tab.notes.append(f"Medians of {r['repeats']} repeats of {r['steps']} steps, entries in turns.")
    return tab, r

"""Simulation throughput of the whole-episode kernel (``engine="njit"``) against the pymunk world.

Usage::

    python bench/episode.py [--repeats 7] [--steps 20000] [--json FILE]

Each repeat runs one trial on the default track and preset with the simulation net
(8 x 5 filters -> [12, 6, 1], ``mode="learn"``, eta 1e-2) and a prebuilt world and
learner, as a study runs them, and times it end to end:

* ``njit``:    :func:`rtcldl.sim.episode.run_episode` (noise draw + kernel + metrics),
* ``pymunk``:  :func:`rtcldl.sim.trial.run_trial` on the kinematic pymunk world,

interleaved in the same run; plus the parts of the njit trial (``reflex``: the same
episode without a learner, i.e. plant + sensors + noise; ``kernel``: the compiled loop
alone with the noise pre-drawn; ``noise``: drawing the noise; ``metrics``: the line
distance after the run).  Medians over the repeats; nothing is asserted.
:func:`measure` returns the same numbers for ``bench/run.py``.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from rtcldl.sim.config import SimConfig
from rtcldl.sim.episode import _Noise, run_episode
from rtcldl.sim.metrics import sensor_midpoints
from rtcldl.sim.trial import make_learner, run_trial
from rtcldl.sim.world import World

#: The issue's target: simulation steps per second on one core (simulation net, njit).
TARGET_STEPS_PER_S = 500_000


def _kernel_only(world: World, learner, steps: int) -> float:
    """Seconds in the compiled loop alone (noise pre-drawn, results not assembled)."""
    from rtcldl.sim import _episode_kernel as K
    from rtcldl.sim.episode import _params, _start_state

    net = learner.network
    lstate, llayout = learner.kernel_args
    par = _params(world, True, None, 10, net.n_layers)
    w0 = np.concatenate([w.ravel() for w in net.initial_weights])
    w0n = np.array([np.linalg.norm(w) for w in net.initial_weights])
    wd = np.zeros((steps // 10 + 1, net.n_layers))
    wds = np.zeros(steps // 10 + 1, dtype=np.int64)
    trace = np.empty((K.N_TRACE, steps))
    st, sensed = _start_state(world), world._out.copy()
    noise = _Noise(world).take(steps)
    t0 = time.perf_counter()
    K.episode_run(world._img, world._local, world._par, noise, 1, sensed, par, st, lstate,
                  llayout, w0, w0n, trace, wd, wds, 0, steps)
    return time.perf_counter() - t0


def measure(steps: int = 20000, repeats: int = 7, pymunk: bool = True) -> dict:
    """Median steps/s of each row (see the module docstring) and the njit/pymunk ratio."""
    cfg = SimConfig()
    world = World(cfg, track="wavy", seed=0)
    fresh = lambda: make_learner(cfg.n_predictors, 1e-2, 0, sim_config=cfg)  # noqa: E731
    run_episode(world, fresh(), 200)  # compile or load the kernels
    rows: dict[str, list[float]] = {k: [] for k in ("njit", "pymunk", "reflex", "kernel", "noise",
                                                    "metrics")}
    lost = []
    for _ in range(repeats):
        lrn = fresh()
        t0 = time.perf_counter()
        res = run_episode(world, lrn, steps)
        rows["njit"].append(time.perf_counter() - t0)
        lost.append(res.steps_run < steps)
        if pymunk:
            lrn = fresh()
            world.reset()
            t0 = time.perf_counter()
            run_trial(world, lrn, steps)
            rows["pymunk"].append(time.perf_counter() - t0)
            world.reset()
        t0 = time.perf_counter()
        run_episode(world, None, steps)
        rows["reflex"].append(time.perf_counter() - t0)
        rows["kernel"].append(_kernel_only(world, fresh(), steps))
        t0 = time.perf_counter()
        _Noise(world).take(steps)
        rows["noise"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        world.track.locate(sensor_midpoints(res.pose, cfg.error_ahead))
        rows["metrics"].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in rows.items() if v}
    out = {"steps": steps, "repeats": repeats, "lost_line": any(lost),
           "seconds": med,
           "steps_per_s": {k: steps / v for k, v in med.items() if k in ("njit", "pymunk", "reflex", "kernel")},
           "us_per_step": {k: 1e6 * v / steps for k, v in med.items()},
           "target_steps_per_s": TARGET_STEPS_PER_S}
    if "pymunk" in med:
        out["ratio_njit_over_pymunk"] = med["pymunk"] / med["njit"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    r = measure(args.steps, args.repeats)
    print(f"simulation throughput, simulation net, {args.steps} steps, median of {args.repeats}")
    print("| row | steps/s | us/step |\n|---|---|---|")
    for k in ("njit", "pymunk", "reflex", "kernel"):
        print(f"| {k} | {r['steps_per_s'][k]:,.0f} | {r['us_per_step'][k]:.3f} |")
    for k in ("noise", "metrics"):
        print(f"| ({k}) | | {r['us_per_step'][k]:.3f} |")
    print(f"njit / pymunk: {r['ratio_njit_over_pymunk']:.1f}x;  target {TARGET_STEPS_PER_S:,} steps/s: "
          f"{'met' if r['steps_per_s']['njit'] >= TARGET_STEPS_PER_S else 'MISSED'}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(r, fh, indent=1)


if __name__ == "__main__":
    main()

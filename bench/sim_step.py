"""Time one simulation step from Python: world (pymunk) + sensors (numba) + learner.

Usage::

    python bench/sim_step.py [--repeats 15] [--steps 2000] [--json FILE]

Prints the median (over repeats; each repeat times ``--steps`` consecutive
closed-loop steps on the default track) of the cost per step of

* ``world``:    ``World.step`` (pymunk kinematic drive + sensor kernel),
* ``learner``:  ``ClosedLoopLearner.step`` on the sensors' predictors,
* ``loop``:     one whole closed-loop step (world + learner + steering law),
  the quantity the issue bounds at 20 us,
* ``trial``:    ``run_trial`` per step (the loop with its trace recording),
* ``dynamic``:  ``World.step`` with the dynamic engine (8 pymunk sub-steps).

Nothing is asserted: speed lives here, not in the tests.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

from rtcldl.sim.config import SimConfig
from rtcldl.sim.trial import make_learner, run_trial
from rtcldl.sim.world import World


def _loop(world, learner, steps, cfg):
    v0, alpha, beta = cfg.v0, cfg.alpha, cfg.beta
    step, lstep = world.step, learner.step
    e, p = world.sense()
    t0 = time.perf_counter()
    for _ in range(steps):
        a = lstep(p, e)
        u = alpha * e + beta * a
        e, p = step(v0 - u, v0 + u)
    return (time.perf_counter() - t0) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    cfg = SimConfig()
    world = World(cfg, track="wavy")
    dyn = World(cfg, track="wavy", engine="dynamic")
    learner = make_learner(cfg.n_predictors, 1e-2, 0)
    _loop(world, learner, 200, cfg)  # warm up (numba cache load, branch predictors)
    res: dict[str, list[float]] = {k: [] for k in ("world", "learner", "loop", "trial", "dynamic")}
    for _ in range(args.repeats):
        world.reset()
        learner.reset()
        e, p = world.sense()
        t0 = time.perf_counter()
        for _ in range(args.steps):
            e, p = world.step(39.0, 41.0)
        res["world"].append((time.perf_counter() - t0) / args.steps)
        if world.lost_line:
            world.reset()
        e, p = world.sense()
        pc = p.copy()
        t0 = time.perf_counter()
        for _ in range(args.steps):
            learner.step(pc, e)
        res["learner"].append((time.perf_counter() - t0) / args.steps)
        world.reset()
        learner.reset()
        res["loop"].append(_loop(world, learner, args.steps, cfg))
        world.reset()
        learner.reset()
        r = run_trial(world, learner, args.steps, record_every=10)
        res["trial"].append(r.wall_time_s / r.steps_run)
        dyn.reset()
        t0 = time.perf_counter()
        for _ in range(args.steps // 4):
            dyn.step(39.0, 41.0)
        res["dynamic"].append((time.perf_counter() - t0) / (args.steps // 4))
    med = {k: statistics.median(v) * 1e6 for k, v in res.items()}
    print(f"simulation step cost, median of {args.repeats} x {args.steps} steps (us/step)")
    for k, v in med.items():
        print(f"  {k:8s} {v:7.2f}")
    print(f"one closed-loop step (world + sensors + learner): {med['loop']:.2f} us (budget 20 us)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"us_per_step_median": med, "repeats": args.repeats, "steps": args.steps}, fh, indent=1)


if __name__ == "__main__":
    main()

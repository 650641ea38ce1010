"""Simulation throughput of the whole-episode kernel (``engine="njit"``) against the pymunk world.

Usage::

    python bench/episode.py [--repeats 7] [--steps 20000] [--profile] [--json FILE]

Each repeat runs one trial on the default track and preset with the simulation net
(8 x 5 filters -> [12, 6, 1], ``mode="learn"``, eta 1e-2) and a prebuilt world and
learner, as a study runs them, and times it end to end:

* ``njit``:    :func:`rtcldl.sim.episode.run_episode` (the whole compiled trial + its result),
* ``pymunk``:  :func:`rtcldl.sim.trial.run_trial` on the kinematic pymunk world,

interleaved in the same run; plus the parts of the njit trial: ``reflex`` (the same
episode without a learner: plant, sensors, noise, metrics), ``learner`` (the learner's
batch kernel ``learner_run`` on the same trial's predictors and errors: the peer that
shows the learner's share), and ``kernel`` (the compiled loop alone).  Medians over the repeats of wall-clock
time and of this thread's CPU time (on a loaded machine the CPU time leaves out the
time the thread waited for a core); nothing is asserted.
:func:`measure` returns the same numbers for ``bench/run.py``; ``--profile`` (:func:`profile`)
breaks a step down: the learner's tick with and without learning, the filter bank alone,
the sensors and the line distance alone on the same trajectory, the loop without a
learner, the noise draw and the wrapper.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from rtcldl.sim.config import SimConfig
from rtcldl.sim.episode import _noise_source, run_episode
from rtcldl.sim.trial import make_learner, run_trial
from rtcldl.sim.world import World

#: The issue's target: simulation steps per second on one core (simulation net, njit).
TARGET_STEPS_PER_S = 500_000


def _kernel_only(world: World, learner, steps: int) -> float:
    """CPU seconds in the compiled loop alone (results not assembled)."""
    from rtcldl.sim import _episode_kernel as K
    from rtcldl.sim.episode import _WINDOWS, _clearances, _params, _start_state, _weights_at

    net = learner.network
    lstate, llayout = learner.kernel_args
    par = _params(world, True, None, 10)
    w_at = _weights_at(lstate, llayout, net.n_layers)
    w0 = np.concatenate([w.ravel() for w in net.initial_weights])
    w0n = np.array([np.linalg.norm(w) for w in net.initial_weights])
    wd = np.zeros((steps // 10 + 1, net.n_layers))
    wds = np.zeros(steps // 10 + 1, dtype=np.int64)
    trace = np.empty((K.N_TRACE, steps))
    st, sensed = _start_state(world), world._out.copy()
    left, rng, buf = _noise_source(world)
    c0 = time.thread_time()
    K.episode_run(world._img, world._local, world._par, left, rng, buf, sensed, par, st, lstate,
                  llayout, w_at, w0, w0n, trace, wd, wds, 0, steps, world.track.points,
                  _WINDOWS, _clearances(world.track))
    return time.thread_time() - c0


def _timed(fn, *args):
    """(wall seconds, CPU seconds of this thread) of one call."""
    c0, t0 = time.thread_time(), time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0, time.thread_time() - c0


def measure(steps: int = 20000, repeats: int = 7, pymunk: bool = True) -> dict:
    """Median steps/s of each row (see the module docstring), wall clock and CPU time, and
    the njit/pymunk ratio."""
    from rtcldl.kernels import learner_run

    cfg = SimConfig()
    world = World(cfg, track="wavy", seed=0)
    fresh = lambda: make_learner(cfg.n_predictors, 1e-2, 0, sim_config=cfg)  # noqa: E731
    res = run_episode(world, fresh(), steps)  # compile or load the kernels
    # the learner's batch kernel on this trial's own inputs: the peer for the learner's share
    P = np.empty((steps, cfg.n_predictors))
    E = res.error.reshape(-1, 1).copy()
    rec = World(cfg, track="wavy", seed=0)
    for t in range(steps):  # the predictors along the same trajectory
        P[t] = rec.place(*res.pose[t])[1]
    wall: dict[str, list[float]] = {k: [] for k in ("njit", "pymunk", "reflex", "learner")}
    cpu: dict[str, list[float]] = {k: [] for k in ("njit", "pymunk", "reflex", "learner", "kernel")}
    for _ in range(repeats):
        rows = [("njit", run_episode, (world, fresh(), steps)),
                ("reflex", run_episode, (world, None, steps))]
        if pymunk:
            rows.append(("pymunk", run_trial, (world, fresh(), steps)))
        lstate, llayout = fresh().kernel_args
        rows.append(("learner", learner_run, (lstate, llayout, P, E, np.empty(steps))))
        for name, fn, args in rows:
            world.reset()
            w, c = _timed(fn, *args)
            wall[name].append(w)
            cpu[name].append(c)
        world.reset()
        cpu["kernel"].append(_kernel_only(world, fresh(), steps))
    med_w = {k: statistics.median(v) for k, v in wall.items() if v}
    med_c = {k: statistics.median(v) for k, v in cpu.items() if v}
    out = {"steps": steps, "repeats": repeats, "lost_line": res.steps_run < steps,
           "wall_steps_per_s": {k: steps / v for k, v in med_w.items()},
           "cpu_steps_per_s": {k: steps / v for k, v in med_c.items()},
           "cpu_us_per_step": {k: 1e6 * v / steps for k, v in med_c.items()},
           "target_steps_per_s": TARGET_STEPS_PER_S}
    if "pymunk" in med_w:
        out["ratio_njit_over_pymunk"] = med_w["pymunk"] / med_w["njit"]
    return out


def profile(steps: int = 20000, repeats: int = 7) -> dict:
    """Where a step of the njit trial goes: CPU us per step of each part, timed alone on the
    same trajectory and inputs (medians), and the shares derived from them."""
    import math as _m

    from rtcldl.kernels import bank_run, learner_tick
    from rtcldl.kernels._jit import kernel
    from rtcldl.sim import _kernels
    from rtcldl.sim._episode_kernel import _noise
    from rtcldl.sim._line_kernel import line_distance
    from rtcldl.sim.episode import _WINDOWS, _clearances

    @kernel
    def ticks(state, layout, P, E, out):  # the learner's tick as the episode calls it
        for t in range(P.shape[0]):
            out[t] = learner_tick(state, layout, P[t], E[t])

    @kernel
    def sensing(img, local, par, pose, noise, out):
        s = 0.0
        for t in range(pose.shape[0]):
            s += _kernels.sense(img, local, par, pose[t, 0], pose[t, 1], pose[t, 2], noise, t, out)
        return s

    @kernel
    def locating(pts, closed, windows, clears, pose, ahead, out):
        h = 0
        for t in range(pose.shape[0]):
            out[t], h = line_distance(pts, closed, windows, clears,
                                      pose[t, 0] + ahead * _m.cos(pose[t, 2]),
                                      pose[t, 1] + ahead * _m.sin(pose[t, 2]), h)

    cfg = SimConfig()
    world = World(cfg, track="wavy", seed=0)
    fresh = lambda: make_learner(cfg.n_predictors, 1e-2, 0, sim_config=cfg)  # noqa: E731
    res = run_episode(world, fresh(), steps)
    P = np.empty((steps, cfg.n_predictors))
    rec = World(cfg, track="wavy", seed=0)
    for t in range(steps):
        P[t] = rec.place(*res.pose[t])[1]
    E = res.error.copy()
    noise = np.random.default_rng(0).normal(0.0, cfg.noise_std, (steps, world._local.shape[0]))

    @kernel
    def drawing(rng, std, gains, buf, steps):  # the episode's own noise draws
        for _ in range(steps):
            for i in range(gains.shape[0]):
                buf[0, i] = _noise(rng, std, gains[i])
    clears = _clearances(world.track)
    pts = world.track.points

    def learner_part(learning: bool) -> float:
        lrn = fresh()
        lrn.learning = learning
        st, ly = lrn.kernel_args
        return _timed(ticks, st, ly, P, E, np.empty(steps))[1]

    def bank_part() -> float:
        bank = fresh().filterbank
        st, ly = bank.kernel_args
        return _timed(bank_run, st, ly, P, np.empty((steps, bank.n_outputs)))[1]

    parts = {"episode kernel": lambda: _kernel_only(world, fresh(), steps),
             "episode kernel, no learner": lambda: _reflex_kernel(world, steps),
             "learner tick": lambda: learner_part(True),
             "learner tick, learning off": lambda: learner_part(False),
             "filter bank": bank_part,
             "sensors": lambda: _timed(sensing, world._img, world._local, world._par, res.pose,
                                       noise, world._out.copy())[1],
             "line distance": lambda: _timed(locating, pts, world.track.closed, _WINDOWS, clears,
                                             res.pose, cfg.error_ahead, np.empty(steps))[1],
             "noise draw": lambda: _timed(drawing, np.random.default_rng(0), cfg.noise_std,
                                          world._local[:, 2].copy(),
                                          np.zeros((1, world._local.shape[0])), steps)[1],
             "whole run_episode": lambda: _timed(run_episode, world, fresh(), steps)[1]}
    for f in parts.values():
        f()  # compile
    times: dict[str, list[float]] = {k: [] for k in parts}
    for _ in range(repeats):
        for k, f in parts.items():
            times[k].append(f())
    us = {k: 1e6 * statistics.median(v) / steps for k, v in times.items()}
    shares = {
        "learn (back-propagation + update)": us["learner tick"] - us["learner tick, learning off"],
        "forward pass (+ tick overhead)": us["learner tick, learning off"] - us["filter bank"],
        "filter bank": us["filter bank"],
        "sensors": us["sensors"],
        "line distance": us["line distance"],
        "plant, actuator, steering, trace": (us["episode kernel, no learner"] - us["sensors"]
                                             - us["line distance"] - us["noise draw"]),
        "learner inside the loop, beyond its tick alone": (us["episode kernel"]
                                                           - us["episode kernel, no learner"]
                                                           - us["learner tick"]),
        "noise draw": us["noise draw"],
        "wrapper (arrays, result)": us["whole run_episode"] - us["episode kernel"],
    }
    return {"cpu_us_per_step": us, "shares_us": shares, "steps": steps, "repeats": repeats}


def _reflex_kernel(world: World, steps: int) -> float:
    """CPU seconds of the compiled loop without a learner."""
    from rtcldl.sim import _episode_kernel as K
    from rtcldl.sim.episode import _WINDOWS, _clearances, _params, _start_state

    par = _params(world, False, None, 10)
    st, sensed = _start_state(world), world._out.copy()
    left, rng, buf = _noise_source(world)
    trace = np.empty((K.N_TRACE, steps))
    c0 = time.thread_time()
    K.episode_run(world._img, world._local, world._par, left, rng, buf, sensed, par, st, np.zeros(1),
                  np.zeros(1, dtype=np.int64), np.zeros((0, 2), dtype=np.int64), np.zeros(0),
                  np.zeros(0), trace, np.zeros((0, 0)), np.zeros(0, dtype=np.int64), 0, steps,
                  world.track.points, _WINDOWS, _clearances(world.track))
    return time.thread_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--profile", action="store_true", help="also break a step down into its parts")
    args = ap.parse_args()
    r = measure(args.steps, args.repeats)
    print(f"simulation throughput, simulation net, {args.steps} steps, median of {args.repeats}")
    print("| row | steps/s (wall) | steps/s (CPU) | CPU us/step |\n|---|---|---|---|")
    for k in ("njit", "pymunk", "reflex", "learner", "kernel"):
        w = r["wall_steps_per_s"].get(k)
        print(f"| {k} | {'' if w is None else f'{w:,.0f}'} | {r['cpu_steps_per_s'][k]:,.0f} | "
              f"{r['cpu_us_per_step'][k]:.3f} |")
    best = r["wall_steps_per_s"]["njit"]
    print(f"njit / pymunk: {r['ratio_njit_over_pymunk']:.1f}x;  target {TARGET_STEPS_PER_S:,} steps/s "
          f"(wall): {'met' if best >= TARGET_STEPS_PER_S else 'MISSED'}")
    if args.profile:
        prof = profile(args.steps, args.repeats)
        r["profile"] = prof
        print("\nwhere a step goes (CPU us per step, each part timed alone, medians)")
        print("| part | us/step |\n|---|---|")
        for k, v in prof["shares_us"].items():
            print(f"| {k} | {v:.3f} |")
        print(f"| (sum: whole run_episode) | {prof['cpu_us_per_step']['whole run_episode']:.3f} |")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(r, fh, indent=1)


if __name__ == "__main__":
    main()

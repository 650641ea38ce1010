"""Per-tick cost of the gradient-following learner (``loop_response``) against T_R = 1.

Usage::

    python bench/adjoint.py [--repeats 9] [--ticks 2000] [--json FILE]

For the paper's two networks (simulation: 8x5 inputs -> [12, 6, 1]; robot:
48x5 -> 11 x [11] + [3]) it times ``learner.run`` per tick (the loop inside
njit, so the Python call overhead does not hide the difference) and
``learner.step`` from Python, for

* ``T_R = 1`` (the default learner),
* ``loop_response=h`` with ``adjoint="delayed"`` (one back-propagation per tick),
* ``loop_response=h`` with ``adjoint="incremental"`` (one per non-zero ``h_j``),

with ``h`` the line follower's ``beta T_R`` impulse response (K = 24, 23
non-zero samples). Medians over repeats, the entries interleaved within each
repeat; ratios are against T_R = 1 measured in the same run. Nothing is
asserted.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

import rtcldl

NETS = {
    "simulation": (8, 5, 3, 10, [12, 6, 1], [1.0]),
    "robot": (48, 5, 5, 10, [11] * 11 + [3], [1.0, 3.0, 5.0]),
}


def line_follower_h() -> np.ndarray:
    from rtcldl.sim import SimConfig
    from rtcldl.zspace import line_follower_loop, loop_response

    return loop_response(line_follower_loop(SimConfig()), normalise="dc")


def make(name: str, h=None, mode: str = "incremental") -> rtcldl.ClosedLoopLearner:
    m, k, tmin, tmax, layers, c = NETS[name]
    bank = rtcldl.FilterBank(m, k, tmin, tmax, q=0.51)
    net = rtcldl.Network(bank.n_outputs, layers, activation="tanh", learning_rate=1e-4, seed=0,
                         init="uniform_symmetric")
    if h is None:
        return rtcldl.ClosedLoopLearner(bank, net, output_weights=c)
    return rtcldl.ClosedLoopLearner(bank, net, output_weights=c, loop_response=h, adjoint=mode)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    h = line_follower_h()
    rng = np.random.default_rng(0)
    out = {"K": int(h.size), "nonzero_h": int(np.count_nonzero(h)), "nets": {}}
    for name in NETS:
        m = NETS[name][0]
        P = 0.1 * rng.standard_normal((args.ticks, m))
        E = 0.01 * rng.standard_normal(args.ticks)
        learners = {"T_R=1": make(name), "delayed": make(name, h, "delayed"),
                    "incremental": make(name, h, "incremental")}
        for lr in learners.values():  # compile / warm up
            lr.run(P[:50], E[:50])
            lr.step(P[0], 0.0)
        batch = {k: [] for k in learners}
        step = {k: [] for k in learners}
        for _ in range(args.repeats):
            for key, lr in learners.items():
                t0 = time.perf_counter()
                lr.run(P, E)
                batch[key].append((time.perf_counter() - t0) / args.ticks * 1e6)
                t0 = time.perf_counter()
                for t in range(args.ticks):
                    lr.step(P[t], float(E[t]))
                step[key].append((time.perf_counter() - t0) / args.ticks * 1e6)
        med = {k: (statistics.median(batch[k]), statistics.median(step[k])) for k in learners}
        out["nets"][name] = {k: {"batch_us": v[0], "step_us": v[1], "batch_ratio": v[0] / med["T_R=1"][0],
                                 "step_ratio": v[1] / med["T_R=1"][1]} for k, v in med.items()}
    print(f"h: line follower beta T_R, K = {out['K']} ({out['nonzero_h']} non-zero); medians of {args.repeats} "
          f"repeats x {args.ticks} ticks")
    print(f"{'net':<11} {'learner':<12} {'run us/tick':>12} {'x T_R=1':>8} {'step us':>9} {'x T_R=1':>8}")
    for name, rows in out["nets"].items():
        for k, v in rows.items():
            print(f"{name:<11} {k:<12} {v['batch_us']:>12.2f} {v['batch_ratio']:>8.2f} {v['step_us']:>9.2f} "
                  f"{v['step_ratio']:>8.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()

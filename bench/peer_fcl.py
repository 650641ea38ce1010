"""rtcldl's tick against the authors' C++ library, in the same run.

The peer is the PyPI package ``feedforward-closedloop-learning`` (GPL; C++
with SWIG bindings), the closest published implementation: it runs the same
kind of tick (a filter bank on every input, a forward pass, a closed-loop
weight update) on the same network shapes.  Its learning rule is forward
error propagation (Porr & Miller 2019) rather than back-propagation, so this
compares the cost of a tick, not the learning.  It is used only here, never
as a dependency.  Install it with::

    apt-get install swig
    pip install setuptools wheel
    pip install --no-build-isolation feedforward-closedloop-learning==2.2.1

Usage: ``python bench/peer_fcl.py [--repeats 9] [--json FILE]``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tick import NETS, make, per_tick_us  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    try:
        import feedforward_closedloop_learning as fcl
    except ImportError:
        print("peer not installed: see this script's docstring", file=sys.stderr)
        return 2

    rng = np.random.default_rng(1)
    results = {}
    T = 5000
    for name, (m, k, tmin, tmax, layers, c) in NETS.items():
        P = 0.1 * rng.normal(size=(T, m))
        E = 0.01 * rng.normal(size=T)
        rows, errs = list(P), [float(e) for e in E]
        learner = make(name)

        def ours(n):
            for t in range(n):
                learner.step(rows[t % T], errs[t % T])

        peer = fcl.FeedforwardClosedloopLearningWithFilterbank(m, layers, k, float(tmin), float(tmax))
        peer.setLearningRate(1e-3)
        peer.seedRandom(0)
        peer.initWeights(1.0, 0, 0)
        prow = [fcl.DoubleVector(list(r)) for r in P]
        perr = [fcl.DoubleVector([e] * m) for e in E]  # FCL takes one error per input

        def theirs(n):
            for t in range(n):
                peer.doStep(prow[t % T], perr[t % T])
                peer.getOutput(0)

        t = per_tick_us({"ours": ours, "theirs": theirs}, {"ours": T, "theirs": 500}, args.repeats)
        r = {"rtcldl_step_us": t["ours"], "fcl_doStep_us": t["theirs"]}
        r["speedup"] = r["fcl_doStep_us"] / r["rtcldl_step_us"]
        results[name] = r

    print("median time per tick (us); the peer's inputs are prebuilt DoubleVectors")
    print(f"{'net':11s} {'rtcldl step':>12s} {'FCL doStep':>12s} {'speed-up':>9s}")
    for name, r in results.items():
        print(f"{name:11s} {r['rtcldl_step_us']:12.3f} {r['fcl_doStep_us']:12.3f} {r['speedup']:8.1f}x")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

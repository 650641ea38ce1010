"""Time one control tick of the two paper networks; compare with the plain-NumPy twin.

Usage::

    python bench/tick.py [--repeats 15] [--json FILE]

For each net it times (median over repeats of many ticks):

* ``ClosedLoopLearner.step`` called from Python (the fused kernel behind it),
* the raw kernel ``rtcldl.kernels.learner_tick`` called from Python,
* the batch kernel ``learner.run`` (the loop inside njit), per tick,
* the plain-NumPy twin of the tick from ``tests/naive.py``,

and the cold start: a new interpreter doing ``import rtcldl``, building the
learner and running its first tick, with a warm numba cache.  Speed-ups are
ratios against the twin measured in the same run.  Nothing here is asserted:
this machine's scheduler jitter reaches tens of milliseconds, so speed lives
in this script, not in the tests.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from naive import naive_learner_from  # noqa: E402  (the tests' NumPy twin)

import rtcldl  # noqa: E402

NETS = {
    # name: (channels, filters, min_period, max_period, layers, output weights)
    "simulation": (8, 5, 3, 10, [12, 6, 1], [1.0]),
    "robot": (48, 5, 5, 10, [11] * 11 + [3], [1.0, 3.0, 5.0]),
}
TARGETS_US = {("simulation", "step"): 1.5, ("robot", "step"): 5.0, ("simulation", "batch"): 1.0}
COLD_TARGET_S = 1.0


def make(name: str, seed: int = 0) -> rtcldl.ClosedLoopLearner:
    m, k, tmin, tmax, layers, c = NETS[name]
    bank = rtcldl.FilterBank(m, k, tmin, tmax, q=0.51)
    net = rtcldl.Network(bank.n_outputs, layers, activation="tanh", learning_rate=1e-3,
                         seed=seed, init="uniform_symmetric")
    return rtcldl.ClosedLoopLearner(bank, net, output_weights=c)


def per_tick_us(fns: dict, n: dict, repeats: int) -> dict:
    """Median over ``repeats`` of (time for ``fn(n)``) / n, in microseconds, per entry.

    The entries take turns within each repeat, so a slow spell of this shared
    machine hits them alike instead of whichever happened to run then.
    """
    for name, fn in fns.items():
        fn(min(n[name], 100))  # warm-up (compilation, caches)
    times = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter_ns()
            fn(n[name])
            times[name].append((time.perf_counter_ns() - t0) / n[name] / 1e3)
    return {name: statistics.median(v) for name, v in times.items()}


def bench_net(name: str, repeats: int) -> dict:
    rng = np.random.default_rng(1)
    m = NETS[name][0]
    T = 20000
    P = 0.1 * rng.normal(size=(T, m))
    E = 0.01 * rng.normal(size=T)
    rows = list(P)          # row views, as a control loop would hand them over
    errs = [float(e) for e in E]

    learner = make(name)
    step = learner.step

    def run_step(n):
        for t in range(n):
            step(rows[t % T], errs[t % T])

    state, layout = learner.kernel_args
    tick = rtcldl.kernels.learner_tick

    def run_kernel(n):
        for t in range(n):
            tick(state, layout, rows[t % T], errs[t % T])

    batch_learner = make(name)

    def run_batch(n):
        batch_learner.run(P[:n], E[:n])

    twin = naive_learner_from(make(name))

    def run_twin(n):
        for t in range(n):
            twin.tick(rows[t % T], errs[t % T])

    res = per_tick_us({"step": run_step, "kernel": run_kernel, "batch": run_batch,
                       "numpy_twin": run_twin},
                      {"step": T, "kernel": T, "batch": T, "numpy_twin": 500}, repeats)
    res["speedup_step"] = res["numpy_twin"] / res["step"]
    res["speedup_batch"] = res["numpy_twin"] / res["batch"]
    return res


COLD = """
import time
t0 = time.perf_counter()
import numpy as np
import rtcldl
bank = rtcldl.FilterBank(8, 5, 3, 10)
net = rtcldl.Network(bank.n_outputs, [12, 6, 1], seed=0)
learner = rtcldl.ClosedLoopLearner(bank, net)
learner.step(np.zeros(8), 0.0)
print(time.perf_counter() - t0)
"""


def cold_start(repeats: int = 5) -> float:
    """Median wall time of import + build + first tick in a fresh interpreter (warm cache)."""
    subprocess.run([sys.executable, "-c", COLD], check=True, capture_output=True)  # warm cache
    times = [float(subprocess.run([sys.executable, "-c", COLD], check=True, capture_output=True,
                                  text=True).stdout) for _ in range(repeats)]
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = ap.parse_args(argv)

    results = {name: bench_net(name, args.repeats) for name in NETS}
    cold = cold_start()

    def verdict(key, value):
        tgt = TARGETS_US.get(key)
        return "" if tgt is None else (f"<= {tgt:.1f} us  " + ("PASS" if value <= tgt else "MISS"))

    print(f"median time per tick (us), {args.repeats} repeats; speed-up = NumPy twin / rtcldl")
    print(f"{'net':11s} {'what':34s} {'us/tick':>9s}  target")
    for name, r in results.items():
        rows = [("step", "fused tick from Python (step)"), ("kernel", "raw kernel learner_tick from Python"),
                ("batch", "batch kernel (learner.run), per tick"), ("numpy_twin", "plain-NumPy twin")]
        for key, label in rows:
            print(f"{name:11s} {label:34s} {r[key]:9.3f}  {verdict((name, key), r[key])}")
        for key, label in (("speedup_step", "speed-up, fused tick"), ("speedup_batch", "speed-up, batch")):
            print(f"{name:11s} {label:34s} {r[key]:8.1f}x  >= 10x  " + ("PASS" if r[key] >= 10 else "MISS"))
    print(f"cold start (import rtcldl + build + first tick, warm cache): {cold:.3f} s  "
          f"<= {COLD_TARGET_S:.1f} s  " + ("PASS" if cold <= COLD_TARGET_S else "MISS"))
    if args.json:
        Path(args.json).write_text(json.dumps({"per_tick_us": results, "cold_start_s": cold,
                                               "repeats": args.repeats}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Where the fused step's time goes at the Python/numba boundary (issue 13).

Times, per tick and interleaved, on both paper nets: the step kernel called from an njit loop
(the kernel's own cost, no boundary), the batch kernel, the same kernel called from a Python
loop through numba's dispatcher, through its compiled entry point with numba's own unboxing
(behind the Python type tests it needs), and through the entry point that ``step`` calls
(borrowed arguments, checked in the wrapper: ``kernels/_unbox``), an empty kernel with the same
three arguments, and ``ClosedLoopLearner.step``.
CPU clock, medians.  ``python bench/call_boundary.py [--ticks N] [--repeats R]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench.nets import NETS, make, signals  # noqa: E402
from rtcldl._checks import F64  # noqa: E402
from rtcldl.kernels._jit import entry as _entry  # noqa: E402
from rtcldl.learner import _entry_step, _plain_step_signature, _step  # noqa: E402


@numba.njit
def _njit_loop(packed, P, E, out):
    for t in range(P.shape[0]):
        out[t] = _step(packed, P[t], E[t])


@numba.njit
def _empty(packed, x, e):
    return e


def _per_tick(fn, n: int) -> float:
    t = time.process_time()
    fn()
    return (time.process_time() - t) / n * 1e6


def measure(spec, ticks: int, repeats: int) -> dict[str, float]:
    P, E = signals(spec, ticks)
    E = np.ascontiguousarray(E, dtype=np.float64)
    rows, errs, out = list(P), [float(e) for e in E], np.empty(ticks)
    lrn = {k: make(spec) for k in ("njit", "batch", "kernel", "step")}
    entry = _entry_step()
    plain = _entry(_step, _plain_step_signature())

    def plain_checked(packed):
        nd = np.ndarray

        def run():
            for x, e in zip(rows, errs):
                if e.__class__ is float and x.__class__ is nd and x.ndim == 1 and x.dtype is F64:
                    plain(packed, x, e)
        return run

    def from_python(f, packed):
        def run():
            for x, e in zip(rows, errs):
                f(packed, x, e)
        return run

    def step_loop():
        s = lrn["step"].step
        for x, e in zip(rows, errs):
            s(x, e)

    entries = {
        "step kernel from an njit loop (no boundary)":
            lambda: _njit_loop(lrn["njit"]._packed, P, E, out),
        "batch kernel (learner.run)": lambda: lrn["batch"].run(P, E),
        "step kernel from a Python loop (numba's dispatcher)": from_python(_step, lrn["kernel"]._packed),
        "step kernel's entry point, numba's unboxing, from a Python loop (no dispatcher)":
            from_python(plain, lrn["kernel"]._packed),
        "the same behind the four Python type tests it needs": plain_checked(lrn["kernel"]._packed),
        "step kernel's entry point with borrowed, checked arguments (what step calls)":
            from_python(entry, lrn["kernel"]._packed),
        "empty kernel, same 3 arguments, from a Python loop": from_python(_empty, lrn["kernel"]._packed),
        "ClosedLoopLearner.step": step_loop,
    }
    for f in entries.values():  # compile and warm
        f()
    times = {k: [] for k in entries}
    for _ in range(repeats):
        for k, f in entries.items():
            times[k].append(_per_tick(f, ticks))
    return {k: float(np.median(v)) for k, v in times.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=9)
    a = ap.parse_args(argv)
    specs = NETS if isinstance(NETS, (list, tuple)) else list(NETS.values())
    print("| net | " + " | ".join(["part", "µs per tick"]) + " |\n|---|---|---|")
    for spec in specs:
        for k, v in measure(spec, a.ticks, a.repeats).items():
            print(f"| {getattr(spec, 'name', spec)} | {k} | {v:.3f} |")
    print(f"\nCPU clock; medians of {a.repeats} interleaved repeats of {a.ticks} ticks.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

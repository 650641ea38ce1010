"""A/B of one control tick in one process: each intrinsic switched off, and an older checkout.

Usage::

    python bench/ab_tick.py [--repeats 21] [--old PATH/TO/rtcldl ...] [--parts] [--bits] [--json FILE]

The package is copied to a temporary directory once per variant, under another
name (``rtcldl_ab_<variant>``), and imported with ``RTCLDL_SIMD`` set for that
variant, so all variants run side by side in this interpreter and take turns
within each repeat (a slow spell of this shared machine hits them alike).
Variants: ``all`` (the default build), ``none`` (``RTCLDL_SIMD=0``) and one
per intrinsic left out (``-vector``, ``-pow2``, ``-views``, ``-unbox``); ``--old`` adds a
copy of another checkout's package.  Reported: the median per-tick time of
``ClosedLoopLearner.step`` and of the batch kernel, for both paper nets, and
each variant's ratio to ``all`` (> 1: slower without it, i.e. the intrinsic pays).
The first run compiles every copy (a few minutes; the copies and their caches stay in
``$TMPDIR/rtcldl-ab``); nothing is asserted.

``--bits`` compares, instead of timing, every variant with ``all`` on the golden cases of
``tests/golden_cases.py`` (both paper nets, 1000 ticks each): how many of ``A_P``, the
weights and the whole state differ bit for bit (``--old`` against the current code is the
check that a speed-up changed no number).

``--parts`` adds, per variant, where a tick's time goes (interleaved with the rest): an empty
kernel with the tick's arguments (numba's dispatch and unboxing), the tick with learning off
(filter bank, forward pass, checks) from Python and in the batch loop, and the bank alone in
its batch loop.  Derived: learn = tick - tick without learning; forward pass and checks =
batch without learning - bank; dispatch = empty kernel.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NETS = {
    "simulation": (8, 5, 3, 10, [12, 6, 1], [1.0]),
    "robot": (48, 5, 5, 10, [11] * 11 + [3], [1.0, 3.0, 5.0]),
}
VARIANTS = {"all": "1", "none": "0", "-vector": "pow2,views,unbox", "-pow2": "vector,views,unbox",
            "-views": "vector,pow2,unbox", "-unbox": "vector,pow2,views"}


def load(name: str, src: Path, simd: str | None, tmp: Path):
    """Import a copy of the package at ``src`` as ``name`` with ``RTCLDL_SIMD=simd``."""
    # copy2 keeps the mtimes, so the kernel cache stamp (and the compiled code) survives reruns
    shutil.copytree(src, tmp / name, ignore=shutil.ignore_patterns("__pycache__"), dirs_exist_ok=True)
    old = os.environ.get("RTCLDL_SIMD")
    if simd is None:
        os.environ.pop("RTCLDL_SIMD", None)
    else:
        os.environ["RTCLDL_SIMD"] = simd
    try:
        return importlib.import_module(name)
    finally:
        if old is None:
            os.environ.pop("RTCLDL_SIMD", None)
        else:
            os.environ["RTCLDL_SIMD"] = old


def make(pkg, net: str):
    m, k, tmin, tmax, layers, c = NETS[net]
    bank = pkg.FilterBank(m, k, tmin, tmax, q=0.51)
    nw = pkg.Network(bank.n_outputs, layers, activation="tanh", learning_rate=1e-3, seed=0,
                     init="uniform_symmetric")
    return pkg.ClosedLoopLearner(bank, nw, output_weights=c)


def _golden_run(pkg, case):
    """``tests/golden_cases.py``'s build and drive of ``case``, on the package ``pkg``."""
    from golden_cases import build, drive

    lrn = build(case, pkg)
    a = drive(case, lrn)
    return a, np.concatenate([w.ravel() for w in lrn.network.weights]), lrn.kernel_args[0].copy()


def bits(pkgs: dict) -> int:
    """Print, per golden case and variant, the entries that differ from ``all`` bit for bit."""
    sys.path.insert(0, str(ROOT / "tests"))
    from golden_cases import CASES, case_name

    print(f"{'case':40s} {'variant':9s} {'A_P':>5s} {'weights':>8s} {'state':>6s}  (entries differing "
          "bit for bit from 'all')")
    for case in CASES:
        ref = _golden_run(pkgs["all"], case)
        for v, pkg in pkgs.items():
            if v == "all":
                continue
            got = _golden_run(pkg, case)
            n = [int(np.count_nonzero(a.view(np.int64) != b.view(np.int64))) for a, b in zip(ref, got)]
            print(f"{case_name(case):40s} {v:9s} {n[0]:5d} {n[1]:8d} {n[2]:6d}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--old", type=Path, action="append", default=[],
                    help="an older checkout's rtcldl/ directory (repeatable: old, old2, ...)")
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help="comma-separated subset of " + ", ".join(VARIANTS))
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                    help="cpu: this thread's CPU time (robust to other processes on a shared "
                         "machine); wall: perf_counter")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--parts", action="store_true", help="also time the parts of a tick")
    ap.add_argument("--bits", action="store_true",
                    help="compare the variants' numbers on the golden cases instead of timing")
    args = ap.parse_args(argv)
    if args.parts:
        import numba

        @numba.njit(error_model="numpy")
        def empty(state, layout, x, error):
            return error

    tmp = Path(tempfile.gettempdir()) / "rtcldl-ab"   # kept: the copies' numba caches live there
    tmp.mkdir(exist_ok=True)
    sys.path.insert(0, str(tmp))
    pkgs = {v: load(f"rtcldl_ab_{v.strip('-').replace('-', '_')}" + ("_off" if v[0] == "-" else ""),
                    ROOT / "rtcldl", simd, tmp)
            for v, simd in VARIANTS.items() if v in args.variants.split(",") or v == "all"}
    for i, old in enumerate(args.old):
        label = "old" if i == 0 else f"old{i + 1}"
        pkgs[label] = load(f"rtcldl_ab_{label}", old, None, tmp)

    if args.bits:
        return bits(pkgs)
    T = args.ticks
    results, paired = {}, {}
    for net in NETS:
        rng = np.random.default_rng(1)
        P = 0.1 * rng.normal(size=(T, NETS[net][0]))
        E = 0.01 * rng.normal(size=T)
        rows, errs = list(P), [float(e) for e in E]
        fns = {}
        for v, pkg in pkgs.items():
            step = make(pkg, net).step
            batch = make(pkg, net)

            def run_step(n, step=step):
                for t in range(n):
                    step(rows[t], errs[t])

            def run_batch(n, batch=batch):
                batch.run(P[:n], E[:n])

            fns[(v, "step")] = run_step
            fns[(v, "batch")] = run_batch
            if args.parts:
                quiet = make(pkg, net)
                quiet.learning = False
                bank = make(pkg, net).filterbank
                Y = np.empty((T, bank.n_outputs))
                st, lay = quiet.kernel_args

                def run_empty(n, st=st, lay=lay):
                    for t in range(n):
                        empty(st, lay, rows[t], errs[t])

                def run_step_off(n, step=quiet.step):
                    for t in range(n):
                        step(rows[t], errs[t])

                def run_batch_off(n, quiet=quiet):
                    quiet.run(P[:n], E[:n])

                def run_bank(n, bank=bank, kernels=pkg.kernels):
                    kernels.bank_run(*bank.kernel_args, P[:n], Y[:n])

                fns[(v, "dispatch")] = run_empty
                fns[(v, "step_nolearn")] = run_step_off
                fns[(v, "batch_nolearn")] = run_batch_off
                fns[(v, "bank")] = run_bank
        for fn in fns.values():
            fn(100)  # compile / warm
        clock = time.thread_time_ns if args.clock == "cpu" else time.perf_counter_ns
        times = {key: [] for key in fns}
        order = list(fns.items())
        for rep in range(args.repeats):
            for key, fn in (order if rep % 2 == 0 else order[::-1]):  # no variant always first
                t0 = clock()
                fn(T)
                times[key].append((clock() - t0) / T / 1e3)
        results[net] = {f"{v}/{what}": statistics.median(ts) for (v, what), ts in times.items()}
        # paired: each repeat's ratio to "all" in that same repeat, then the median of those
        paired[net] = {f"{v}/{what}": statistics.median(
            a / b for a, b in zip(ts, times[("all", what)])) for (v, what), ts in times.items()}

    print(f"median us per tick ({args.clock} clock) over {args.repeats} repeats of {T} ticks; "
          "ratio = median over repeats of (variant / all in the same repeat)")
    print(f"{'net':11s} {'variant':9s} {'step':>8s} {'ratio':>6s} {'batch':>8s} {'ratio':>6s}")
    for net, r in results.items():
        for v in pkgs:
            s, b = r[f"{v}/step"], r[f"{v}/batch"]
            print(f"{net:11s} {v:9s} {s:8.3f} {paired[net][f'{v}/step']:6.3f} {b:8.3f} "
                  f"{paired[net][f'{v}/batch']:6.3f}")
    if args.parts:
        print(f"\nparts (us per tick): {'dispatch':>9s} {'bank':>6s} {'fwd+chk':>8s} {'learn':>6s} "
              f"{'step':>6s} {'batch':>6s}")
        for net, r in results.items():
            for v in pkgs:
                g = {k.split("/")[1]: x for k, x in r.items() if k.startswith(v + "/")}
                print(f"{net:11s} {v:9s} {g['dispatch']:9.3f} {g['bank']:6.3f} "
                      f"{g['batch_nolearn'] - g['bank']:8.3f} {g['step'] - g['step_nolearn']:6.3f} "
                      f"{g['step']:6.3f} {g['batch']:6.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"per_tick_us": results, "paired_ratio_to_all": paired, "repeats": args.repeats,
             "clock": args.clock}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Section 4: a fresh interpreter doing ``import rtcldl``, building the sim-net learner and its first tick.

Timed inside the child from its first statement (before ``import numpy``) to
the first ``A_P``; the child's whole wall time (interpreter start and exit
included) is kept too.  Warm cache: numba's on-disk cache already holds the
kernels (one untimed run fills it).  Cold cache: every run gets a new empty
``NUMBA_CACHE_DIR``, so the kernels the first tick needs are compiled.
"""
from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .sizes import Sizes
from .table import Table

CHILD = """
import time
t0 = time.perf_counter()
import numpy as np
import rtcldl
t_import = time.perf_counter()
bank = rtcldl.FilterBank(8, 5, 3, 10, q=0.51)
net = rtcldl.Network(bank.n_outputs, [12, 6, 1], activation="tanh", seed=0)
learner = rtcldl.ClosedLoopLearner(bank, net)
learner.step(np.zeros(8), 0.0)
t1 = time.perf_counter()
print(t_import - t0, t1 - t0)
"""
ROOT = Path(__file__).resolve().parents[1]


def _child(env: dict) -> tuple[float, float, float]:
    """(import s, import + build + first tick s, whole process s) of one fresh interpreter."""
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", CHILD], check=True, capture_output=True, text=True,
                         env=env, cwd=ROOT)
    wall = time.perf_counter() - t0
    imp, first = (float(v) for v in out.stdout.split())
    return imp, first, wall


def run(sizes: Sizes) -> tuple[Table, dict]:
    tab = Table("Cold start: fresh interpreter, `import rtcldl` + build + first tick (simulation net)",
                ["numba cache", "runs", "import rtcldl s", "import + build + first tick s",
                 "whole process s"])
    data = {}
    env = dict(os.environ)
    if sizes.cold_runs:
        _child(env)  # fills the cache if a kernel file changed since the last run
        runs = [_child(env) for _ in range(sizes.cold_runs)]
        med = [statistics.median(v) for v in zip(*runs)]
        tab.add("warm", len(runs), *med)
        data["warm"] = {"import_s": med[0], "first_tick_s": med[1], "process_s": med[2], "runs": runs}
    if sizes.cold_cache_runs:
        runs = []
        for _ in range(sizes.cold_cache_runs):
            d = tempfile.mkdtemp(prefix="rtcldl-cold-")
            try:
                runs.append(_child({**env, "NUMBA_CACHE_DIR": d}))
            finally:
                shutil.rmtree(d, ignore_errors=True)
        med = [statistics.median(v) for v in zip(*runs)]
        tab.add("cold (empty NUMBA_CACHE_DIR)", len(runs), *med)
        data["cold"] = {"import_s": med[0], "first_tick_s": med[1], "process_s": med[2], "runs": runs}
    else:
        tab.add("cold (empty NUMBA_CACHE_DIR)", 0, None, None, "skipped (--quick: each run compiles)")
        data["cold"] = {"absent": "skipped in --quick"}
    return tab, data

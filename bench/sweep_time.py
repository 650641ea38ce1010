"""The sweep target: 1020 trials (10 eta x 34 seeds x 3 tracks, 5000 steps each), njit engine, 2 jobs.

``rtcldl sweep --grid FILE --engine njit --jobs 2 --out DIR`` run as a fresh
process into a new, empty ``DIR`` each time (a sweep resumes from what is in
``DIR``, so reusing it would time nothing), wall time of the whole command.
1020 rather than 1000 trials because 1000 does not split into 3 tracks; the
time is compared with the target unscaled.
"""
from __future__ import annotations

import importlib.util
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GRID = """[fixed]
steps = 5000
engine = "njit"
mode = "learn"
[grid]
learning_rate = [{etas}]
seed = [{seeds}]
track = ["wavy", "oval", "twisty"]
"""
N_ETA, N_SEEDS = 10, 34


def available() -> str | None:
    if importlib.util.find_spec("rtcldl.cli.sweep") is None:
        return "pending (rtcldl sweep absent)"
    from rtcldl.sim.trial import trial

    try:
        trial("wavy", mode="learn", steps=10, engine="njit")
    except ValueError as exc:
        if "engine" in str(exc):
            return "pending (engine njit absent)"
        raise
    return None


def grid_text() -> str:
    etas = ", ".join(f"{v:.6g}" for v in np.logspace(-4, -1, N_ETA))
    return GRID.format(etas=etas, seeds=", ".join(str(s) for s in range(N_SEEDS)))


def run(runs: int, jobs: int = 2) -> dict:
    """Median wall time (s) of ``runs`` sweeps, each into a new directory."""
    why = available()
    if why:
        return {"absent": why}
    times, counts = [], []
    for _ in range(runs):
        d = Path(tempfile.mkdtemp(prefix="rtcldl-sweep-"))
        try:
            (d / "grid.toml").write_text(grid_text())
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "rtcldl.cli", "sweep", "--grid", str(d / "grid.toml"),
                            "--jobs", str(jobs), "--out", str(d / "out")], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
            lines = (d / "out" / "trials.jsonl").read_text().splitlines()
            counts.append(sum(1 for ln in lines if ln.strip()))
        finally:
            shutil.rmtree(d, ignore_errors=True)
    return {"seconds": statistics.median(times), "runs": times, "trials": counts,
            "grid_trials": N_ETA * N_SEEDS * 3, "jobs": jobs}

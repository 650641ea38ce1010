"""The sweep target: 1005 trials (5 eta x 67 seeds x 3 tracks, 5000 steps each), njit engine, 2 jobs.

``rtcldl sweep --grid examples/sweep_1000.toml --jobs 2 --out DIR`` (the
repository's grid file when it is there, else the same grid written here) run
as a fresh process into a new, empty ``DIR`` each time (a sweep resumes from
what is in ``DIR``, so reusing it would time nothing); the wall time of the
whole command, process start included.  1005 rather than 1000 trials because
1000 does not split into 3 tracks; the time is compared with the target unscaled.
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

GRID = """[fixed]
steps = 5000
engine = "njit"
mode = "learn"
[grid]
learning_rate = [1e-5, 1e-4, 1e-3, 1e-2, 1e-1]
seed = [{seeds}]
track = ["wavy", "oval", "twisty"]
"""
N_ETA, N_SEEDS = 5, 67
ROOT = Path(__file__).resolve().parents[1]
GRID_FILE = ROOT / "examples" / "sweep_1000.toml"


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
    if GRID_FILE.exists():
        return GRID_FILE.read_text()
    return GRID.format(seeds=", ".join(str(s) for s in range(N_SEEDS)))


def run(runs: int, jobs: int = 2, grid: str | None = None) -> dict:
    """Median wall time (s) of ``runs`` sweeps, each into a new directory (``grid``: TOML text,
    default the target's grid, which needs the njit engine)."""
    why = available() if grid is None else None
    if why:
        return {"absent": why}
    times, counts = [], []
    for _ in range(runs):
        d = Path(tempfile.mkdtemp(prefix="rtcldl-sweep-"))
        try:
            (d / "grid.toml").write_text(grid or grid_text())
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "rtcldl.cli", "sweep", "--grid", str(d / "grid.toml"),
                            "--jobs", str(jobs), "--out", str(d / "out"), "--no-progress"], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
            lines = (d / "out" / "trials.jsonl").read_text().splitlines()
            counts.append(sum(1 for ln in lines if ln.strip()))
        finally:
            shutil.rmtree(d, ignore_errors=True)
    return {"seconds": statistics.median(times), "runs": times, "trials": counts,
            "grid_trials": N_ETA * N_SEEDS * 3, "jobs": jobs}

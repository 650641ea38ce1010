"""How much each section runs: the full bench, ``--quick`` and the test's ``--smoke``."""
from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class Sizes:
    repeats: int = 15             # rounds of every interleaved timing (>= 5)
    ticks: int = 20000            # ticks per timed call: rtcldl step and batch
    slow_ticks: int = 400         # NumPy twin, torch, FCL threads off
    fcl_thread_ticks: int = 40    # FCL with its default threading (milliseconds a tick)
    scaling_inputs: tuple[int, ...] = (40, 120, 240, 500, 1000, 2000)
    scaling_depths: tuple[int, ...] = (1, 2, 4, 8, 12, 16)
    scaling_ticks: int = 4000
    sim_steps: int = 5000         # steps of one simulated trial
    sim_repeats: int = 5
    cold_runs: int = 5            # fresh interpreters, warm cache
    cold_cache_runs: int = 5      # fresh interpreters, empty numba cache (each compiles)
    robot_runs: int = 5           # `rtcldl robot --sim` runs
    robot_steps: int = 300        # ticks of each (30 Hz on the wall clock)
    sweep: bool = True            # the 1000-trial sweep target (needs `rtcldl sweep`)
    agree_ticks: int = 200        # ticks of the torch-vs-rtcldl agreement check


FULL = Sizes()
QUICK = replace(FULL, repeats=5, ticks=5000, slow_ticks=150, fcl_thread_ticks=10,
                scaling_inputs=(40, 240, 1000, 2000), scaling_depths=(1, 4, 12, 16), scaling_ticks=1000,
                sim_steps=2000, cold_runs=5, cold_cache_runs=0, robot_runs=5, robot_steps=45,
                sweep=False)
# the test's: everything tiny, no subprocesses but one of each kind
SMOKE = replace(QUICK, ticks=200, slow_ticks=20, fcl_thread_ticks=2, scaling_inputs=(40, 80),
                scaling_depths=(1, 2), scaling_ticks=50, sim_steps=50, sim_repeats=5, cold_runs=0,
                robot_runs=0, robot_steps=0, agree_ticks=30)

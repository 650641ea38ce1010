"""What padding the robot net's layers to a multiple of four could give at most (issue 13).

Times the batch tick (``learner.run``) of the robot net, 240 inputs -> eleven hidden layers
-> outputs, with hidden layers of 11 (three outputs, the paper's net) and of 12 (four outputs,
so that every layer is a multiple of four), interleaved in every repeat.  The 12-wide net
has 12 % more weights; if it is not clearly faster, padding the 11-wide layers (a change of
the state layout) cannot pay much either.  CPU clock; prints the medians and the paired
median ratio.  ``python bench/width_ab.py [--ticks N] [--repeats R]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench.nets import NETS, NetSpec, make, signals  # noqa: E402


def specs() -> dict[int, NetSpec]:
    """The robot net as it is (width 11) and with every layer a multiple of four (width 12)."""
    robot = NETS["robot"]
    wide = NetSpec("robot-12", robot.channels, robot.filters, robot.min_period, robot.max_period,
                   (12,) * 11 + (4,), robot.output_weights + (0.0,))
    return {11: robot, 12: wide}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=10000)
    ap.add_argument("--repeats", type=int, default=21)
    args = ap.parse_args(argv)
    nets = specs()
    runs = {}
    for width, spec in nets.items():
        P, E = signals(spec, args.ticks)
        lrn = make(spec)
        lrn.run(P, E)  # compile and warm
        runs[width] = (lrn, P, E)
    times: dict[int, list[float]] = {w: [] for w in runs}
    for _ in range(args.repeats):
        for width, (lrn, P, E) in runs.items():
            t = time.process_time()
            lrn.run(P, E)
            times[width].append((time.process_time() - t) / args.ticks * 1e6)
    for width, spec in nets.items():
        n_weights = sum(o * i for o, i in spec.weights)
        print(f"{spec.label:40s} {n_weights:5d} weights  batch {np.median(times[width]):.3f} us/tick")
    ratio = np.median(np.array(times[11]) / np.array(times[12]))
    print(f"width 11 / width 12, paired median over {args.repeats} repeats: {ratio:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

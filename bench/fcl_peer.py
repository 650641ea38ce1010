"""The authors' C++ library as a peer: ``feedforward-closedloop-learning`` (FCL) 2.2.1.

FCL (GPL; C++ behind SWIG) runs the same kind of tick as rtcldl -- a filter
bank on every input, a forward pass and a closed-loop weight update -- on the
same shapes, but its learning rule is forward error propagation (Porr &
Miller 2019): the error enters at the inputs and travels forwards with the
activations, instead of being back-propagated from the output.  So the rows
compare the cost of a tick, not what is learned.  It is a bench-only peer,
never a dependency.

Threads: FCL's layers start worker threads for the forward pass and for
learning on every ``doStep`` by default (``NUM_THREADS`` of them per layer).
``FCLLayer.setUseThreads(0)`` on every layer turns that off; both modes are
timed.
"""
from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

from .nets import LEARNING_RATE, NetSpec

INSTALL = ("apt-get install swig && pip install setuptools wheel && "
           "pip install --no-build-isolation feedforward-closedloop-learning==2.2.1")


def available() -> str | None:
    """None if FCL imports, else a sentence saying how to install it."""
    try:
        import feedforward_closedloop_learning  # noqa: F401
    except ImportError:
        return f"not installed: {INSTALL}"
    return None


@contextlib.contextmanager
def _quiet():
    """FCL's C++ prints "Thread execution if OFF" once per layer; keep it off our output."""
    import ctypes

    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    libc.fflush(None)
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in saved:
            os.dup2(devnull, fd)
        yield
    finally:
        libc.fflush(None)  # anything C still buffers goes to devnull too
        for fd, keep in saved.items():
            os.dup2(keep, fd)
            os.close(keep)
        os.close(devnull)


class FCLTick:
    """One FCL learner on the shapes of ``spec``; ``tick(t)`` runs tick ``t`` of the signals.

    The inputs are converted to FCL's ``DoubleVector`` once, before timing
    (what is timed is ``doStep`` and reading the outputs to form ``A_P``).
    FCL takes one error per input, so the scalar error is repeated.
    """

    def __init__(self, spec: NetSpec, P: np.ndarray, E: np.ndarray, threads: bool):
        import feedforward_closedloop_learning as fcl

        self.threads = threads
        self.peer = fcl.FeedforwardClosedloopLearningWithFilterbank(
            spec.channels, list(spec.layers), spec.filters, float(spec.min_period), float(spec.max_period))
        self.peer.setLearningRate(LEARNING_RATE)
        self.peer.setActivationFunction(fcl.FCLNeuron.TANH)
        self.peer.seedRandom(0)
        self.peer.initWeights(1.0, 0, 0)
        if not threads:
            with _quiet():
                for i in range(self.peer.getNumLayers()):
                    self.peer.getLayer(i).setUseThreads(0)
        self.c = [float(v) for v in spec.output_weights]
        self.rows = [fcl.DoubleVector(list(r)) for r in P]
        self.errs = [fcl.DoubleVector([float(e)] * spec.channels) for e in E]
        self.T = len(self.rows)

    def run(self, n: int, start: int = 0) -> float:
        """Run ``n`` ticks; return the last ``A_P``."""
        peer, rows, errs, T, c = self.peer, self.rows, self.errs, self.T, self.c
        a = 0.0
        for t in range(start, start + n):
            peer.doStep(rows[t % T], errs[t % T])
            a = 0.0
            for i, ci in enumerate(c):
                a += ci * peer.getOutput(i)
        return a

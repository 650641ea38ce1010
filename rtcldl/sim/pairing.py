"""A learner that pairs the error with an older forward pass (``LearnerConfig.lag >= 2``).

:class:`rtcldl.ClosedLoopLearner` pairs ``E_t`` with the forward pass of tick ``t - 1``
(``lag=1``): right when an action shows in the error one tick later.  Through an actuator
with a delay of ``d`` ticks and a motor lag, an action first shows ``d + 1`` ticks later and
mostly later still, so the update correlates ``E_t`` with activity that has not yet had any
effect on it.  :class:`DelayedPairing` learns from ``E_t`` against the forward pass of tick
``t - lag`` instead (re-running that pass on the stored filter-bank output with the current
weights), then runs the pass that gives ``A_P(t)``: the simplest form of the delayed adjoint
(one tap).  It uses only the public :class:`~rtcldl.FilterBank` / :class:`~rtcldl.Network`
API and costs a second forward pass per tick.  ``lag=1`` gives the same trial as
``ClosedLoopLearner(lag=1)`` (tested).
"""
from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

__all__ = ["DelayedPairing"]


class DelayedPairing:
    """Filter bank + network, learning from ``E_t`` against the forward pass of ``t - lag``.

    Parameters
    ----------
    filterbank : rtcldl.FilterBank
    network : rtcldl.Network
        One output (``A_P = y_0``).
    lag : int
        Ticks between the forward pass and the error it is paired with (>= 1).
    """

    def __init__(self, filterbank: Any, network: Any, lag: int) -> None:
        if isinstance(lag, bool) or not isinstance(lag, int) or lag < 1:
            raise ValueError(f"lag must be an int >= 1, got {lag!r}")
        if network.n_outputs != 1:
            raise ValueError(f"network must have one output, got {network.n_outputs}")
        self.filterbank, self.network, self.lag = filterbank, network, lag
        self.learning = True
        self._hist: deque = deque(maxlen=lag)

    def reset(self) -> None:
        """Clear the filter bank and the stored passes (the weights stay)."""
        self.filterbank.reset()
        self._hist.clear()

    def step(self, predictors: Any, error: float) -> float:
        """One tick: learn from ``error`` (``E_t``), then return ``A_P(t)`` for ``predictors``."""
        u = np.array(self.filterbank.step(predictors), dtype=np.float64)
        if self.learning and len(self._hist) == self.lag:
            self.network.forward(self._hist[0])
            self.network.learn(float(error))
        y = self.network.forward(u)
        self._hist.append(u)
        return float(y[0])

"""Exceptions raised by rtcldl."""
from __future__ import annotations


class DivergenceError(RuntimeError):
    """A weight update would have made a weight non-finite, so it was not applied.

    Attributes
    ----------
    layer : int or None
        Index of the first layer whose update diverged (None when the network's
        output itself became non-finite).
    step : int
        The tick (ClosedLoopLearner) or update (Network) at which it happened.
    """

    def __init__(self, message: str, layer: int | None, step: int):
        super().__init__(message)
        self.layer = layer
        self.step = step

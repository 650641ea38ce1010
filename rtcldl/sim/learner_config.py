"""The simulated robot's learner configuration (the paper's 8 x 5 filters -> [12, 6, 1])."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

__all__ = ["LearnerConfig", "LOOP_RESPONSES"]

#: ``LearnerConfig.loop_response``: how the learner credits ``E`` to past actions.
LOOP_RESPONSES = (None, "measured")


@dataclass(frozen=True)
class LearnerConfig:
    """The simulated robot's learner: the paper's 8 x 5 filters -> [12, 6, 1] network.

    Not physics (``rtcldl.zspace`` does not need it), but kept beside
    :class:`SimConfig` so that a trial is fully described by the two.

    Parameters
    ----------
    n_filters, min_period, max_period, q :
        Filter bank: ``n_filters`` lowpass filters per predictor, periods
        ``min_period..max_period`` steps, damping ``q`` (paper: 5, 3, 10, 0.51).
    layer_sizes : tuple of int
        Neurons per layer (paper: 12, 6, 1).
    activation : str
        Activation of every layer.
    init, init_scale :
        Weight initialisation (see :class:`rtcldl.Network`).  The default is
        symmetric uniform with per-layer scales ``(1.0, 1.0, 0.0)``: hidden
        weights ``U[-1, 1]``, whose tanh units respond strongly to the filtered
        predictors (so the output layer learns quickly from them), and an output
        layer that starts at **zero** (a scale of 0 means a zero layer).  The untrained network therefore outputs
        ``A_P = 0`` exactly: every trial starts as a reflex-only robot, whatever
        the seed, and neither the size nor the direction of the predictive
        steering is built in.  (The reference library's all-positive
        ``U[0, 1]``-style init happens to steer the right way from the start,
        crediting the init with part of the learning; a non-zero random output
        layer adds a random steering bias that can throw the robot off the line
        before it has learnt.)  A zero output layer does not stall learning:
        its first update is ``eta * E * h``, after which the error reaches the
        hidden layers too.
    lag : int
        Learner timing: 0 or 1 (see :class:`rtcldl.ClosedLoopLearner`), or ``k >= 2`` to
        pair ``E_t`` with the forward pass of tick ``t - k``
        (:class:`rtcldl.sim.pairing.DelayedPairing`, for a plant with actuation delay).
    loop_response : {None, "measured"}
        None: the paper's rule (``T_R = 1``: learn from ``E`` itself).
        ``"measured"``: follow the gradient of ``1/2 sum E^2`` through the reflex
        loop (``ClosedLoopLearner(loop_response=h, adjoint="incremental")``), with
        ``h`` the closed-loop impulse response of ``E`` to an ``A_P`` pulse
        measured in the trial's own world
        (:func:`rtcldl.sim.loopresponse.measured_loop_response`, ``K`` =
        ``loop_response_len`` samples, unit DC gain).  Needs ``lag`` 0 or 1.
    loop_response_len : int
        ``K`` for ``loop_response="measured"`` (90 covers the ``paper`` preset's
        ringing to 0.1 % of its peak).
    """

    n_filters: int = 5
    min_period: float = 3.0
    max_period: float = 10.0
    q: float = 0.51
    layer_sizes: tuple[int, ...] = (12, 6, 1)
    activation: str = "tanh"
    init: str = "uniform_symmetric"
    init_scale: tuple[float, ...] | float | None = (1.0, 1.0, 0.0)
    lag: int = 1
    loop_response: str | None = None
    loop_response_len: int = 90

    def __post_init__(self) -> None:
        if self.loop_response not in LOOP_RESPONSES:
            raise ValueError(f"loop_response must be one of {LOOP_RESPONSES}, got {self.loop_response!r}")
        k = self.loop_response_len
        if isinstance(k, bool) or not isinstance(k, int) or k < 2:
            raise ValueError(f"loop_response_len must be an int >= 2, got {k!r}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-friendly dict of every parameter."""
        d = dataclasses.asdict(self)
        d["layer_sizes"] = list(self.layer_sizes)
        if isinstance(self.init_scale, tuple):
            d["init_scale"] = list(self.init_scale)
        return d

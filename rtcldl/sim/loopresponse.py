"""The reflex loop's response ``h[k] = dE_t/dA_P(t-k)``, measured in the simulated world.

For ``ClosedLoopLearner(loop_response=h)`` (the gradient-following learner):
the closed-loop impulse response of the error ``E`` to a small pulse of the
predictive action ``A_P``, measured on a straight line in the same
:class:`~rtcldl.sim.world.World` (so the preset's actuation delay and motor
lag are in it, whatever the analytic model in ``rtcldl.zspace`` covers).

Method: with the noise off, the robot follows ``Track.straight`` under the
reflex alone for ``warmup`` ticks (the wheels reach ``V0``), then one run adds
``A_P = +pulse`` for one tick and a twin run ``-pulse``; ``h`` is their
difference over ``2 pulse`` (a central difference: even-order terms of the
sensor's nonlinearity cancel).  With ``controller`` (a
:class:`~rtcldl.sim.controllers.PID`) the reflex term is that PID's output,
as in ``run_trial(..., controller=pid)``: the response of the loop the learner
actually sits in.  Indexing follows ``run_trial``: the action of
tick ``t`` moves the world at the step after it, so ``h[0] = 0``
(``lag=1``) and each tick of actuation delay adds one more leading zero.
"""
from __future__ import annotations

import math

import numpy as np

from rtcldl.sim.config import SimConfig
from rtcldl.sim.controllers import PID

__all__ = ["measured_loop_response"]


def measured_loop_response(config: SimConfig | None = None, n: int = 90, *, pulse: float = 1e-3,
                           warmup: int = 60, normalise: str = "dc",
                           controller: PID | None = None) -> np.ndarray:
    """``h[k] = dE_t/dA_P(t-k)``, ``k = 0..n-1``, of the reflex loop of ``config``'s world.

    Parameters
    ----------
    config : SimConfig, optional
        The world (default: ``SimConfig()``); its ``noise_std`` is set to 0 here.
    n : int
        ``K``, the number of samples (``>= 2``).  The ``paper`` preset's loop
        rings for about 90 ticks (``|h|`` below 0.1 % of its peak after 90).
    pulse : float
        Size of the ``A_P`` pulse (small: the response must stay linear).
    warmup : int
        Reflex-only ticks before the pulse.
    normalise : {"dc", "l1", "l2", "none"}
        ``"dc"``: ``h / |sum h|`` (unit DC gain, as
        :func:`rtcldl.zspace.loop_response` does, so that a learning rate means
        what it means with ``T_R = 1``); ``"l1"``: ``h / sum |h|`` and ``"l2"``:
        ``h / sqrt(sum h^2)`` (unit energy) for a loop with integral action,
        whose DC gain is 0 (the integral rejects a constant ``A_P``); the paper's
        ``h = [1]`` has all three norms 1.  Unit energy keeps the power of a white
        regressor filtered through ``h`` (the gradient learner's step size, as
        with ``T_R = 1``); ``l1`` shrinks a long, ringing ``h`` much more.
        ``"none"``: ``dE/dA_P`` as measured.
    controller : PID, optional
        The reflex term is ``controller.step(E)`` instead of ``E`` (it is reset
        before each of the two runs; the object is left reset).

    Returns
    -------
    numpy.ndarray
        ``(n,)`` float64.
    """
    from rtcldl.sim.track import Track
    from rtcldl.sim.world import World

    cfg = SimConfig() if config is None else config
    if not isinstance(cfg, SimConfig):
        raise TypeError(f"config must be a SimConfig, got {type(cfg).__name__}")
    for name, v, lo in (("n", n, 2), ("warmup", warmup, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
    if isinstance(pulse, bool) or not isinstance(pulse, (int, float)) or not math.isfinite(pulse) \
            or not 0 < pulse <= 0.1:
        raise ValueError(f"pulse must be a number in (0, 0.1], got {pulse!r}")
    if normalise not in ("dc", "l1", "l2", "none"):
        raise ValueError(f"normalise must be 'dc', 'l1', 'l2' or 'none', got {normalise!r}")
    if controller is not None and not isinstance(controller, PID):
        raise TypeError(f"controller must be a PID or None, got {type(controller).__name__}")
    cfg = cfg.replace(noise_std=0.0)
    # long enough that the robot stays on the line for warmup + n ticks at V0
    length = 100.0 + 2.0 * cfg.v0 * cfg.dt * (warmup + n)
    runs = []
    for sign in (1.0, -1.0):
        world = World(cfg, track=Track.straight(length))
        e, _ = world.place(50.0, 0.0, 0.0)
        out = np.empty(n)
        if controller is not None:
            controller.reset()
        for t in range(warmup + n):
            if t >= warmup:
                out[t - warmup] = e
            r = e if controller is None else controller.step(e)
            u = cfg.alpha * r + (cfg.beta * sign * pulse if t == warmup else 0.0)
            e, _ = world.step(cfg.v0 - u, cfg.v0 + u)
        runs.append(out)
    if controller is not None:
        controller.reset()
    h = (runs[0] - runs[1]) / (2.0 * pulse)
    if normalise == "l1":
        h = h / float(np.sum(np.abs(h)))
    elif normalise == "l2":
        h = h / math.sqrt(float(np.sum(h * h)))
    elif normalise == "dc":
        dc = float(np.sum(h))
        if dc == 0.0:
            raise ValueError("the measured loop response has zero DC gain; give normalise='none'")
        h = h / abs(dc)
    return np.ascontiguousarray(h, dtype=np.float64)

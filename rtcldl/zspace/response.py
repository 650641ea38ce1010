"""The loop response ``h`` that the gradient-following learner back-propagates through.

``h[k] = dE_t / dA_P(t-k)`` for ``k = 0..K-1``: the first ``K`` samples of the
impulse response of the reflex-loop transfer function ``T_R`` (times the gain
from the network's action to the loop input, e.g. the line follower's
``beta``). With ``ClosedLoopLearner(..., lag=1)`` the action returned at tick
``t`` first changes ``E`` at ``t+1``, so ``h[0] = 0`` for any strictly proper
loop.
"""
from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from rtcldl.zspace.models import ReflexLoop, time_response


def _t_r(model: Any):
    import control

    if isinstance(model, ReflexLoop):
        return model.T_R
    if hasattr(model, "T_R_action"):  # LineFollowerModel: dE/dA_P = beta T_R
        return model.T_R_action
    if isinstance(model, control.TransferFunction):
        return model
    raise TypeError(f"model must be a ReflexLoop, a LineFollowerModel or a python-control TransferFunction "
                    f"(T_R itself), got {type(model).__name__}")


def loop_response(model: Any, n: int | None = None, *, gain: float = 1.0, tol: float = 1e-4,
                  max_len: int = 400, normalise: str = "none") -> np.ndarray:
    """``h[k] = dE_t/dA_P(t-k)``, ``k = 0..K-1``, for ``ClosedLoopLearner(loop_response=h)``.

    Parameters
    ----------
    model : ReflexLoop, LineFollowerModel or control.TransferFunction
        The loop (``T_R`` is used; ``T_R_action`` for a line-follower model) or
        a model of ``T_R`` itself (e.g. one identified from data).
    n : int, optional
        ``K``, the number of samples. Default: the shortest length after which
        every ``|h[k]|`` is below ``tol * max|h|`` (at most ``max_len``; a
        marginally stable ``T_R``, such as an integrator without a reflex, is
        cut at ``max_len``).
    gain : float
        Factor from the network's action to the loop input.
    normalise : {"none", "dc"}
        ``"none"``: the exact gradient of ``1/2 sum E^2``. ``"dc"``: ``h / |sum h|``,
        the same direction with unit gain at DC, so that a learning rate means
        what it means with ``T_R = 1`` (whose ``e = E`` is ``-T_R`` at unit DC gain).

    Returns
    -------
    numpy.ndarray
        ``(K,)`` float64, C-contiguous.
    """
    if isinstance(gain, bool) or not isinstance(gain, numbers.Real) or not np.isfinite(gain):
        raise ValueError(f"gain must be a finite real number, got {gain!r}")
    if normalise not in ("none", "dc"):
        raise ValueError(f"normalise must be 'none' or 'dc', got {normalise!r}")
    sys = _t_r(model)
    if n is not None:
        if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        return _normalised(time_response(sys, int(n)).y * float(gain), normalise)
    if isinstance(max_len, bool) or not isinstance(max_len, numbers.Integral) or max_len < 2:
        raise ValueError(f"max_len must be an integer >= 2, got {max_len!r}")
    if not (isinstance(tol, numbers.Real) and 0.0 < tol < 1.0):
        raise ValueError(f"tol must be in (0, 1), got {tol!r}")
    h = time_response(sys, int(max_len)).y * float(gain)
    peak = float(np.max(np.abs(h)))
    if peak == 0.0:
        raise ValueError("model: T_R's impulse response is zero over max_len samples")
    above = np.nonzero(np.abs(h) >= tol * peak)[0]
    k = int(max(above[-1] + 1, 2))
    return _normalised(h[:k], normalise)


def _normalised(h: np.ndarray, normalise: str) -> np.ndarray:
    if normalise == "dc":
        dc = float(np.sum(h))
        if not np.isfinite(dc) or abs(dc) < 1e-12 * max(1.0, float(np.sum(np.abs(h)))):
            raise ValueError("model: h has no finite non-zero DC gain; use normalise='none'")
        h = h / abs(dc)
    return np.ascontiguousarray(h)

"""The activations: ``f`` and ``f'`` of one value or one layer (codes: ``layout.ACT_*``).

A leaf of the tick's reading path: these call nothing but the fenced ``tanh_``, and a reader
takes them on their contract (``y = f(s)``, ``f'(s)`` from ``s`` and ``y``).  Public, for a
user's ``@njit`` code.
"""
from __future__ import annotations

from ._intrinsics import tanh_
from ._jit import kernel
from .layout import ACT_LINEAR, ACT_SIGMOID_CENTERED, ACT_TANH


@kernel
def activate(code: int, s: float) -> float:
    """Return ``f(s)`` for activation ``code``.

    Parameters
    ----------
    code : int
        Activation code (``rtcldl.kernels.ACTIVATIONS``: tanh 0, sigmoid_centered 1, linear 2, relu 3).
    s : float
        Pre-activation.

    Returns
    -------
    float
        ``f(s)``.
    """
    if code == ACT_TANH:
        return tanh_(s)
    if code == ACT_SIGMOID_CENTERED:
        return 0.5 * tanh_(0.5 * s)
    if code == ACT_LINEAR:
        return s
    return s if s > 0.0 else 0.0


@kernel
def activate_all(code: int, s, y):
    """``y[j] = f(s[j])`` for a whole layer; one branch per layer, so each loop vectorises."""
    n = s.shape[0]
    if code == ACT_TANH:
        for j in range(n):
            y[j] = tanh_(s[j])
    elif code == ACT_SIGMOID_CENTERED:
        for j in range(n):
            y[j] = 0.5 * tanh_(0.5 * s[j])
    elif code == ACT_LINEAR:
        for j in range(n):
            y[j] = s[j]
    else:
        for j in range(n):
            v = s[j]
            y[j] = v if v > 0.0 else 0.0


@kernel
def activate_derivative(code: int, s: float, y: float) -> float:
    """Return ``f'(s)`` given ``s`` and ``y = f(s)`` (the cheaper of the two is used).

    Parameters
    ----------
    code : int
        Activation code.
    s : float
        Pre-activation.
    y : float
        ``f(s)``.

    Returns
    -------
    float
        ``f'(s)``.
    """
    if code == ACT_TANH:
        return 1.0 - y * y
    if code == ACT_SIGMOID_CENTERED:
        return (0.5 + y) * (0.5 - y)
    if code == ACT_LINEAR:
        return 1.0
    return 1.0 if s > 0.0 else 0.0

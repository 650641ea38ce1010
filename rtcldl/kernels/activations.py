"""Activation functions and their derivatives, selected by an integer code."""
from __future__ import annotations

import math

from ._jit import kernel
from .layout import ACT_LINEAR, ACT_SIGMOID_CENTERED, ACT_TANH


@kernel
def activate(code: int, s: float) -> float:
    """Return ``f(s)`` for activation ``code`` (see ``rtcldl.kernels.ACTIVATIONS``)."""
    if code == ACT_TANH:
        # expm1 form: 30 % faster than libm's tanh here, still within 1 ulp-ish,
        # accurate near 0, and exact limits (+-1) once expm1 overflows.
        if s > 20.0:
            return 1.0
        em = math.expm1(2.0 * s)
        return em / (em + 2.0)
    if code == ACT_SIGMOID_CENTERED:
        # exp(-s) overflows below -709; the limit is exactly -0.5.
        if s < -700.0:
            return -0.5
        return 1.0 / (1.0 + math.exp(-s)) - 0.5
    if code == ACT_LINEAR:
        return s
    return s if s > 0.0 else 0.0


@kernel
def activate_derivative(code: int, s: float, y: float) -> float:
    """Return ``f'(s)`` given ``s`` and ``y = f(s)`` (the cheaper of the two is used)."""
    if code == ACT_TANH:
        return 1.0 - y * y
    if code == ACT_SIGMOID_CENTERED:
        return (0.5 + y) * (0.5 - y)
    if code == ACT_LINEAR:
        return 1.0
    return 1.0 if s > 0.0 else 0.0

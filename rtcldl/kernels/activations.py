"""Activation functions and their derivatives, selected by an integer code.

``tanh`` is computed here without libm: a libm call per neuron is ~8 ns and
keeps LLVM from vectorising a layer's activation loop, which made tanh the
largest single cost of the robot net's tick.  ``tanh_(x)`` uses

    tanh|x| = -m / (2 + m),   m = expm1(-2|x|) in (-1, 0],

with ``expm1`` by Cody-Waite range reduction ``y = k ln2 + r``, ``|r| <= ln2/2``,
a degree-13 Taylor polynomial for ``expm1(r)`` (truncation < 1e-17 relative),
and ``expm1(y) = 2^k expm1(r) + (2^k - 1)`` (both terms exact in binary).  It is
within a few ulp of ``numpy.tanh`` everywhere (tested), exact at 0 and +-1, odd,
and propagates NaN.  ``sigmoid_centered(s) = 1/(1 + e^-s) - 1/2`` is the exact
identity ``tanh(s/2)/2``.
"""
from __future__ import annotations

import math

import numpy as np

from ._bits import pow2
from ._jit import kernel
from .layout import ACT_LINEAR, ACT_SIGMOID_CENTERED, ACT_TANH

_LN2_HI = 6.93147180369123816490e-01   # ln 2 with trailing zero bits: k*_LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00


@kernel(inline=True)
def tanh_(x: float) -> float:
    """``tanh(x)``, branch-free so that a loop over it vectorises (see the module docstring)."""
    y = -2.0 * abs(x)
    y = -44.0 if y < -44.0 else y       # tanh is exactly +-1 beyond; keeps 2^k normal; keeps NaN
    kf = np.floor(y * _INV_LN2 + 0.5)   # a float: NaN stays NaN
    r = (y - kf * _LN2_HI) - kf * _LN2_LO
    p = 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    em_r = (p * r) * r + r              # expm1(r)
    two_k = pow2(kf)
    m = two_k * em_r + (two_k - 1.0)    # expm1(y)
    return math.copysign(-m / (2.0 + m), x)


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

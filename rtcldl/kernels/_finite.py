"""Finiteness tests that survive the fastmath flags.

``x - x != 0`` looks like a NaN/inf test, but with ``reassoc`` LLVM may
rewrite ``(a + b) - (a + b)`` to 0 -- and numba's own ``math.isfinite`` is
implemented exactly that way, so under our flags an overflowing weight update
passed it (found by the tests).  ``abs(x) <= DBL_MAX`` is a single ordered
compare, false for NaN and +-inf, which only ``nnan``/``ninf`` could fold, and
those two flags are never set (see ``_jit.FASTMATH``).  Kernels use
``isfinite`` below, never ``math.isfinite``.
"""
from __future__ import annotations

import math

from ._jit import kernel

_DBL_MAX = 1.7976931348623157e308


@kernel
def isfinite(x: float) -> bool:
    """True unless ``x`` is NaN or +-inf (safe under the fastmath flags)."""
    return abs(x) <= _DBL_MAX


@kernel
def all_finite(v) -> bool:
    """True if no entry of 1-D ``v`` is NaN or +-inf."""
    ok = True
    for i in range(v.shape[0]):
        ok &= abs(v[i]) <= _DBL_MAX
    return ok


@kernel
def absmax(v) -> float:
    """``max |v|`` over a 1-D array; NaN if any entry is NaN (inf if any is inf)."""
    m = 0.0
    nan = False
    for i in range(v.shape[0]):
        a = abs(v[i])
        m = max(m, a)
        nan |= math.isnan(a)
    return math.nan if nan else m


@kernel
def abssum(v) -> float:
    """``sum |v|``: an upper bound of ``max |v|`` that costs one vectorised pass.

    All terms are >= 0, so a NaN or inf entry cannot cancel: the result is
    NaN or inf exactly when some entry is.
    """
    t = 0.0
    for i in range(v.shape[0]):
        t += abs(v[i])
    return t

"""The biquad recursions a tick runs: a filter bank's sample and the error filter's cascade.

A leaf of the tick's reading path, taken on its contract: each kernel is scipy's ``sosfilt``
recursion (transposed direct form II, sections ``[b0, b1, b2, 1, a1, a2]``), tested against
``scipy.signal.sosfilt`` sample by sample (``tests/test_filterbank.py``,
``tests/test_kernels_learner.py``).  A bank's output is channel-major: ``out[c*K + k]`` is
channel ``c`` through filter ``k``.  Public, for a user's ``@njit`` code.
"""
from __future__ import annotations

from ._jit import kernel
from .layout import KIND_IIR


@kernel
def sos_filter_step(sos, z, x: float, commit: bool) -> float:
    """One sample through a cascade of biquads (scipy's ``sosfilt`` recursion).

    Parameters
    ----------
    sos : (n_sections, 6) float64
        Sections ``[b0, b1, b2, 1, a1, a2]``.
    z : (n_sections, 2) float64
        Transposed direct-form II state; written only if ``commit``.
    x : float
        Input sample.
    commit : bool
        Keep the step (False lets a caller look at the output first).

    Returns
    -------
    float
        The output sample.
    """
    for k in range(sos.shape[0]):
        y = sos[k, 0] * x + z[k, 0]
        if commit:
            z0 = sos[k, 1] * x - sos[k, 4] * y + z[k, 1]
            z[k, 1] = sos[k, 2] * x - sos[k, 5] * y
            z[k, 0] = z0
        x = y
    return x


@kernel
def sos_bank_step(sos, zi, x, out):
    """Advance K parallel biquads on every channel by one sample.

    Parameters
    ----------
    sos : (K, 6) float64, rows ``[b0, b1, b2, 1, a1, a2]`` (scipy layout, a0 = 1).
    zi : (m*K, 2) float64, transposed direct-form II state, updated in place.
    x : (m,) float64 input sample per channel.
    out : (m*K,) float64, written channel-major.
    """
    nf = sos.shape[0]
    # Filter by filter: its coefficients stay in registers for every channel (channel by
    # channel they were reloaded after each store, which might alias them: ~20 % slower).
    for k in range(nf):
        b0 = sos[k, 0]
        b1 = sos[k, 1]
        b2 = sos[k, 2]
        a1 = sos[k, 4]
        a2 = sos[k, 5]
        for c in range(x.shape[0]):
            xc = x[c]
            r = c * nf + k
            y = b0 * xc + zi[r, 0]
            zi[r, 0] = b1 * xc - a1 * y + zi[r, 1]
            zi[r, 1] = b2 * xc - a2 * y
            out[r] = y


@kernel
def delay_bank_step(taps, x, out):
    """Shift a K-tap delay line per channel; ``out[c*K + k] = x_c[t - k]``.

    Parameters
    ----------
    taps : (m*K,) float64
        The delay line itself (the previous ``out``).
    x : (m,) float64
        Input sample per channel.
    out : (m*K,) float64
        Written channel-major; may be the same array as ``taps``.
    """
    m = x.shape[0]
    nf = taps.shape[0] // m
    for c in range(m):
        base = c * nf
        for k in range(nf - 1, 0, -1):
            out[base + k] = taps[base + k - 1]
        out[base] = x[c]


@kernel(inline=True)
def _bank_advance(kind, coef, zi, x, out):
    """One sample through a bank of either kind (``BANK_KIND``): biquads or a delay line."""
    if kind == KIND_IIR:
        sos_bank_step(coef, zi, x, out)
    else:
        delay_bank_step(out, x, out)

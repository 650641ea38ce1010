"""Filter-bank kernels.

Two primitive kernels on plain arrays (``sos_bank_step`` for K parallel
biquads per channel, ``delay_bank_step`` for a tapped delay line) and a
``bank_step``/``bank_run`` pair that works on a FilterBank's flat
``(state, layout)`` arrays.  Outputs are channel-major:
``out[c*K + k]`` is channel ``c`` through filter ``k``.
"""
from __future__ import annotations

from ._finite import all_finite
from ._jit import kernel
from ._views import view1d, view2d
from .layout import (
    BANK_KIND,
    BANK_NCH,
    BANK_NF,
    BANK_OFF_COEF,
    BANK_OFF_OUT,
    BANK_OFF_STATE,
    ERR_X_NONFINITE,
    ERR_X_SHAPE,
    KIND_IIR,
    OK,
)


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
    for c in range(x.shape[0]):
        xc = x[c]
        for k in range(nf):
            r = c * nf + k
            y = sos[k, 0] * xc + zi[r, 0]
            zi[r, 0] = sos[k, 1] * xc - sos[k, 4] * y + zi[r, 1]
            zi[r, 1] = sos[k, 2] * xc - sos[k, 5] * y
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


@kernel
def _bank_arrays(state, layout):
    """The accessor of a bank record: borrowed views ``(coef, zi, out)`` (kernel-internal).

    ``coef`` is ``(K, 6)`` SOS, ``zi`` the ``(m*K, 2)`` filter state, ``out`` the
    ``(m*K,)`` output (for a delay line, the delay line itself).
    """
    n = layout[BANK_NCH] * layout[BANK_NF]
    return (view2d(state, layout[BANK_OFF_COEF], layout[BANK_NF], 6),
            view2d(state, layout[BANK_OFF_STATE], n, 2),
            view1d(state, layout[BANK_OFF_OUT], n))


@kernel
def bank_check(layout, x) -> int:
    """Return a status code for input ``x``: ``OK``, wrong length, or non-finite."""
    if x.shape[0] != layout[BANK_NCH]:
        return ERR_X_SHAPE
    if not all_finite(x):
        return ERR_X_NONFINITE
    return OK


@kernel
def _bank_advance(state, layout, x):
    """``bank_step`` without the input check (for callers that already checked)."""
    sos, zi, out = _bank_arrays(state, layout)
    if layout[BANK_KIND] == KIND_IIR:
        sos_bank_step(sos, zi, x, out)
    else:
        delay_bank_step(out, x, out)


@kernel
def bank_step(state, layout, x) -> int:
    """Filter one sample of every channel through a FilterBank's flat state.

    Parameters
    ----------
    state : (size,) float64
        The bank's state (``FilterBank.kernel_args[0]``).
    layout : (7,) int64
        The bank's layout (``FilterBank.kernel_args[1]``).
    x : (m,) float64
        One sample per channel.

    Returns
    -------
    int
        ``OK``, ``ERR_X_SHAPE`` or ``ERR_X_NONFINITE``; on anything but ``OK`` no
        state has changed.  The result is the bank's output (``bank_output``).
    """
    st = bank_check(layout, x)
    if st != OK:
        return st
    _bank_advance(state, layout, x)
    return OK


@kernel
def bank_output(state, layout):
    """The bank's current output.

    Parameters
    ----------
    state : (size,) float64
        The bank's state (``FilterBank.kernel_args[0]``).
    layout : (7,) int64
        The bank's layout (``FilterBank.kernel_args[1]``).

    Returns
    -------
    (m*K,) float64
        An owned view of the ``out`` field (safe to keep), channel-major.
    """
    o = layout[BANK_OFF_OUT]
    return state[o:o + layout[BANK_NCH] * layout[BANK_NF]]


@kernel
def bank_run(state, layout, X, Y) -> int:
    """Run ``bank_step`` over the rows of ``X``.

    Parameters
    ----------
    state : (size,) float64
        The bank's state (``FilterBank.kernel_args[0]``).
    layout : (7,) int64
        The bank's layout (``FilterBank.kernel_args[1]``).
    X : (T, m) float64
        One sample per channel per row.
    Y : (T, m*K) float64
        Written: the output of each row.

    Returns
    -------
    int
        Rows completed; it stops at the first bad row.
    """
    out = _bank_arrays(state, layout)[2]
    for t in range(X.shape[0]):
        if bank_step(state, layout, X[t]) != OK:
            return t
        Y[t, :] = out
    return X.shape[0]

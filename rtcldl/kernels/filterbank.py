"""The FilterBank object's kernels on its flat ``(state, layout)`` arrays.

The per-sample arithmetic (``sos_bank_step``, ``delay_bank_step``) is in
``primitives.py`` and the accessor of the bank record in ``layout.py``; a
learner's tick calls those directly.  Outputs are channel-major:
``out[c*K + k]`` is channel ``c`` through filter ``k``.
"""
from __future__ import annotations

from ._jit import kernel
from .biquads import _bank_advance
from .layout import BANK_KIND, BANK_NCH, BANK_NF, BANK_OFF_OUT, OK, _bank_arrays, _input_status


@kernel
def bank_check(layout, x) -> int:
    """Return a status code for input ``x``: ``OK``, wrong length, or non-finite."""
    return _input_status(x, layout[BANK_NCH])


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
    coef, zi, out = _bank_arrays(state, layout)
    _bank_advance(layout[BANK_KIND], coef, zi, x, out)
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

"""The fused closed-loop learner tick and its batch loop.

One tick does, on the learner's combined ``(state, layout)`` arrays::

    lag == 1:  learn from E_t against the previous forward pass,
               then filter p_t and run the forward pass -> A_P(t)
    lag == 0:  filter p_t, forward -> A_P(t), then learn from E_t

with ``A_P = c . y`` and, if an error filter is configured, ``e = (T_R * E)``
instead of ``e = E``.  The kernels return ``A_P`` and leave a status code in
the state (``learner_status``); a non-finite return value means "look at the
status".  Nothing is allocated per tick.
"""
from __future__ import annotations

import math

from ._finite import all_finite, isfinite
from ._jit import kernel
from ._views import view1d, view2d
from .filterbank import _bank_advance, _bank_views, bank_check
from .layout import (
    ERR_E_NONFINITE, ERR_E_SHAPE, ERR_OUTPUT_NONFINITE, FLAG_ESCRATCH, FLAG_LEARNING,
    FLAG_STATUS, FLAG_TICKS, LRN_LAG, LRN_LEN_BANK, LRN_LEN_NET, LRN_LLEN_BANK, LRN_LLEN_NET,
    LRN_LOFF_BANK, LRN_LOFF_NET, LRN_NOUT, LRN_NSEC, LRN_OFF_BANK, LRN_OFF_C, LRN_OFF_EFCOEF,
    LRN_OFF_EFSTATE, LRN_OFF_FLAGS, LRN_OFF_NET, NS_HAS_FORWARD, OK,
)
from .learn import network_learn_stored
from .network import _error, _forward, _output


@kernel
def sos_filter_step(sos, z, x: float, commit: bool) -> float:
    """One sample through a cascade of biquads (scipy's ``sosfilt`` recursion).

    ``z`` is the ``(n_sections, 2)`` state; it is only written if ``commit``,
    so a caller can look at the output before deciding to keep the step.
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
def learner_parts(state, layout):
    """Views ``(bank_state, bank_layout, net_state, net_layout)`` of a learner."""
    ob = layout[LRN_OFF_BANK]
    bs = state[ob:ob + layout[LRN_LEN_BANK]]
    lb = layout[LRN_LOFF_BANK]
    bl = layout[lb:lb + layout[LRN_LLEN_BANK]]
    on = layout[LRN_OFF_NET]
    ns = state[on:on + layout[LRN_LEN_NET]]
    ln = layout[LRN_LOFF_NET]
    nl = layout[ln:ln + layout[LRN_LLEN_NET]]
    return bs, bl, ns, nl


@kernel
def _parts(state, layout):
    """Borrowed views of :func:`learner_parts` (kernel-internal)."""
    return (view1d(state, layout[LRN_OFF_BANK], layout[LRN_LEN_BANK]),
            view1d(layout, layout[LRN_LOFF_BANK], layout[LRN_LLEN_BANK]),
            view1d(state, layout[LRN_OFF_NET], layout[LRN_LEN_NET]),
            view1d(layout, layout[LRN_LOFF_NET], layout[LRN_LLEN_NET]))


@kernel
def learner_status(state, layout) -> int:
    """Code of the last divergence (``ERR_DIVERGED + layer`` or
    ``ERR_OUTPUT_NONFINITE``); 0 if none since the last ``learner_clear_status``."""
    return int(state[layout[LRN_OFF_FLAGS] + FLAG_STATUS])


@kernel
def learner_clear_status(state, layout):
    state[layout[LRN_OFF_FLAGS] + FLAG_STATUS] = OK


@kernel
def _set_status(state, layout, st):
    state[layout[LRN_OFF_FLAGS] + FLAG_STATUS] = st
    return math.nan


@kernel
def _learn(state, layout, ns, nl, e) -> int:
    """Error filter (if any), then back-propagation and update; filter state is
    committed only when the update succeeds."""
    n_out = layout[LRN_NOUT]
    nsec = layout[LRN_NSEC]
    slot = _error(ns, nl)
    n_e = e.shape[0]
    if nsec > 0:
        oc = layout[LRN_OFF_EFCOEF]
        sos = view2d(state, oc, nsec, 6)
        oz = layout[LRN_OFF_EFSTATE]
        for k in range(n_e):
            slot[k] = sos_filter_step(sos, view2d(state, oz + 2 * nsec * k, nsec, 2), e[k], False)
    else:
        for k in range(n_e):
            slot[k] = e[k]
    if n_e == 1:
        for k in range(1, n_out):
            slot[k] = slot[0]
    learning = state[layout[LRN_OFF_FLAGS] + FLAG_LEARNING] != 0.0
    if learning and ns[NS_HAS_FORWARD] != 0.0:
        st = network_learn_stored(ns, nl)
        if st != OK:
            return st
    if nsec > 0:
        oc = layout[LRN_OFF_EFCOEF]
        oz = layout[LRN_OFF_EFSTATE]
        sos = view2d(state, oc, nsec, 6)
        for k in range(n_e):
            sos_filter_step(sos, view2d(state, oz + 2 * nsec * k, nsec, 2), e[k], True)
    return OK


@kernel
def learner_check(state, layout, x, e) -> int:
    """Status of a tick's inputs without running it: ``OK`` or the first problem."""
    bs, bl, ns, nl = _parts(state, layout)
    st = bank_check(bl, x)
    if st != OK:
        return st
    if e.shape[0] != 1 and e.shape[0] != layout[LRN_NOUT]:
        return ERR_E_SHAPE
    if not all_finite(e):
        return ERR_E_NONFINITE
    return OK


@kernel
def _tick(state, layout, x, e) -> float:
    """A tick on inputs already accepted by ``learner_check``."""
    bs, bl, ns, nl = _parts(state, layout)
    n_out = layout[LRN_NOUT]
    lag1 = layout[LRN_LAG] == 1
    if lag1:
        st = _learn(state, layout, ns, nl, e)
        if st != OK:
            return _set_status(state, layout, st)
    _bank_advance(bs, bl, x)
    st = _forward(ns, nl, _bank_views(bs, bl)[2])
    if st != OK:
        return _set_status(state, layout, ERR_OUTPUT_NONFINITE)
    y = _output(ns, nl)
    oc = layout[LRN_OFF_C]
    a = 0.0
    for k in range(n_out):
        a += state[oc + k] * y[k]
    if not lag1:
        st = _learn(state, layout, ns, nl, e)
        if st != OK:
            return _set_status(state, layout, st)
    state[layout[LRN_OFF_FLAGS] + FLAG_TICKS] += 1.0
    return a


@kernel
def learner_tick(state, layout, x, error: float) -> float:
    """One control tick with a scalar closed-loop error (broadcast to every output).

    Parameters
    ----------
    state, layout : the learner's arrays (``ClosedLoopLearner.kernel_args``).
    x : (m,) float64 predictors ``p_t``.
    error : closed-loop error ``E_t``.

    Returns
    -------
    A_P(t) as a float.  NaN means the tick did not complete: either its input
    was refused (nothing was written; ``learner_check`` says why) or the
    update diverged (``learner_status`` holds ``ERR_DIVERGED + layer``).
    """
    # Validate before the scratch slot is written: a refused call writes nothing.
    if not isfinite(error):
        return math.nan
    bs, bl, ns, nl = _parts(state, layout)
    if bank_check(bl, x) != OK:
        return math.nan
    slot = layout[LRN_OFF_FLAGS] + FLAG_ESCRATCH
    e = view1d(state, slot, 1)
    e[0] = error
    return _tick(state, layout, x, e)


@kernel
def _checked_tick(state, layout, x, e) -> float:
    # A refused input returns before anything is written, so the caller can
    # re-derive the reason with learner_check and the state is untouched.
    if learner_check(state, layout, x, e) != OK:
        return math.nan
    return _tick(state, layout, x, e)


@kernel
def learner_tick_vec(state, layout, x, e) -> float:
    """As ``learner_tick`` with one error per output (``e`` of length ``n_out``)."""
    return _checked_tick(state, layout, x, e)


@kernel
def learner_run(state, layout, P, E, out) -> int:
    """Batch loop: ``out[t] = tick(P[t], E[t])`` for every row, inside njit.

    ``P`` is (T, m); ``E`` is (T, 1) for a scalar error per tick or (T, n_out).
    Returns the number of ticks completed; it stops at the first refused tick
    and leaves its status in the state.
    """
    for t in range(P.shape[0]):
        a = _checked_tick(state, layout, P[t], E[t])
        if not isfinite(a):
            return t
        out[t] = a
    return P.shape[0]

"""The gradient-following learner tick: the delayed adjoint of the reflex loop.

With ``h[k] = dE_t/dA_P(t-k)`` (``k < K``) the gradient of ``J = 1/2 sum_t E_t^2``
is ``sum_s e~_s dA_P(s)/dw`` with ``e~_s = sum_k h_k E_{s+k}``. ``e~_s`` is known
once ``E_{s+K-1}`` is, so the learner keeps the last ``K`` forward passes (the
network input and every layer's ``s`` and ``y``) in a ring and, at tick ``t``,
back-propagates ``e = -e~_s c`` through the stored pass of tick ``s = t-K+1``
against the current weights. Built from the public kernels (``learner_parts``,
``bank_step``, ``network_forward``, ``network_learn``); nothing is allocated
per tick.

``MODE_INCREMENTAL`` spends ``E_t`` at once instead: ``-h_j E_t c`` through
each stored pass of tick ``t-j`` (up to ``K`` back-propagations per tick, no
added delay; for a one-layer linear net this is filtered-x). Both modes sum to
the same gradient.

Adjoint layout (int64): a header (``ADJ_*``) then ``n_seg`` ``(offset, length)``
pairs locating the pass inside the network's state (built in ``rtcldl._adjoint``
from the one field declaration there). Adjoint state (float64): the fields
``h (K)``, ``errors (K)``, ``ring (K, P)``, ``e (n_out)``, ``c (n_out)``,
``count (1)``, ``status (1)``.
"""
from __future__ import annotations

import math

from ._intrinsics import isfinite, view1d, view2d
from ._jit import kernel
from .filterbank import bank_check, bank_output, bank_step
from .layout import ERR_OUTPUT_NONFINITE, OK
from .netapi import learner_parts, network_forward, network_learn, network_output

ADJ_K = 0
ADJ_P = 1
ADJ_NSEG = 2
ADJ_LAG = 3
ADJ_NOUT = 4
ADJ_OFF_H = 5
ADJ_OFF_ERR = 6
ADJ_OFF_RING = 7
ADJ_OFF_E = 8
ADJ_OFF_C = 9
ADJ_OFF_COUNT = 10
ADJ_OFF_STATUS = 11
ADJ_LEARNING = 12  # index of the learner's "learning" flag in the learner's state
ADJ_TICKS = 13     # index of the learner's tick counter in the learner's state
ADJ_MODE = 14      # MODE_DELAYED or MODE_INCREMENTAL
ADJ_HDR = 15

MODE_DELAYED = 0
MODE_INCREMENTAL = 1


@kernel
def _copy_pass(ns, alayout, row, store: bool):
    """Copy the pass held by the network's state into ``row`` (``store``) or back."""
    j = 0
    for g in range(alayout[ADJ_NSEG]):
        off = alayout[ADJ_HDR + 2 * g]
        n = alayout[ADJ_HDR + 2 * g + 1]
        if store:
            for i in range(n):
                row[j + i] = ns[off + i]
        else:
            for i in range(n):
                ns[off + i] = row[j + i]
        j += n


@kernel
def _forward_and_store(astate, alayout, bs, bl, ns, nl, x, ring, t, c) -> float:
    bank_step(bs, bl, x)
    if network_forward(ns, nl, bank_output(bs, bl)) != OK:
        return math.nan
    _copy_pass(ns, alayout, ring[t % alayout[ADJ_K]], True)
    y = network_output(ns, nl)
    a = 0.0
    for k in range(alayout[ADJ_NOUT]):
        a += c[k] * y[k]
    return a


@kernel
def adjoint_tick(lstate, llayout, astate, alayout, x, error: float) -> float:
    """One tick of ``ClosedLoopLearner(loop_response=h)``; returns ``A_P(t)``.

    NaN means the tick did not complete: a refused input (nothing written) or a
    status in ``astate`` (``ERR_DIVERGED + layer``: weights unchanged;
    ``ERR_OUTPUT_NONFINITE``).
    """
    bs, bl, ns, nl = learner_parts(lstate, llayout)
    if bank_check(bl, x) != OK or not isfinite(error):
        return math.nan
    K = alayout[ADJ_K]
    nout = alayout[ADJ_NOUT]
    h = view1d(astate, alayout[ADJ_OFF_H], K)
    errs = view1d(astate, alayout[ADJ_OFF_ERR], K)
    ring = view2d(astate, alayout[ADJ_OFF_RING], K, alayout[ADJ_P])
    e = view1d(astate, alayout[ADJ_OFF_E], nout)
    c = view1d(astate, alayout[ADJ_OFF_C], nout)
    t = int(astate[alayout[ADJ_OFF_COUNT]])
    lag0 = alayout[ADJ_LAG] == 0
    a = 0.0
    if lag0:
        a = _forward_and_store(astate, alayout, bs, bl, ns, nl, x, ring, t, c)
        if a != a:
            astate[alayout[ADJ_OFF_STATUS]] = ERR_OUTPUT_NONFINITE
            return math.nan
    learning = lstate[alayout[ADJ_LEARNING]] != 0.0
    if learning and alayout[ADJ_MODE] == MODE_INCREMENTAL:
        # E_t's share of every stored pass's gradient, now: h_j E_t through the pass of t-j.
        for j in range(0 if lag0 else 1, K):
            if h[j] == 0.0 or t - j < 0:
                continue
            _copy_pass(ns, alayout, ring[(t - j) % K], False)
            for k in range(nout):
                e[k] = -h[j] * error * c[k]
            st = network_learn(ns, nl, e)
            if st != OK:
                astate[alayout[ADJ_OFF_STATUS]] = st
                return math.nan
        learning = False
    s = t - K + 1
    if s >= 0 and learning:
        # e~_s = sum_k h_k E_{s+k}; E_t (k = K-1) is not in the ring yet.
        et = h[K - 1] * error
        for k in range(K - 1):
            et += h[k] * errs[(s + k) % K]
        _copy_pass(ns, alayout, ring[s % K], False)
        for k in range(nout):
            e[k] = -et * c[k]
        st = network_learn(ns, nl, e)
        if st != OK:
            astate[alayout[ADJ_OFF_STATUS]] = st
            return math.nan
    errs[t % K] = error
    if not lag0:
        a = _forward_and_store(astate, alayout, bs, bl, ns, nl, x, ring, t, c)
        if a != a:
            astate[alayout[ADJ_OFF_STATUS]] = ERR_OUTPUT_NONFINITE
            return math.nan
    astate[alayout[ADJ_OFF_COUNT]] = t + 1.0
    lstate[alayout[ADJ_TICKS]] += 1.0
    return a


@kernel
def adjoint_run(lstate, llayout, astate, alayout, P, E, out) -> int:
    """Batch loop of :func:`adjoint_tick` inside njit; returns the ticks completed."""
    for t in range(P.shape[0]):
        a = adjoint_tick(lstate, llayout, astate, alayout, P[t], E[t])
        if not isfinite(a):
            return t
        out[t] = a
    return P.shape[0]

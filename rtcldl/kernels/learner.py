"""The fused closed-loop learner tick and its batch loop -- and the map of the kernels.

One tick does, on the learner's combined ``(state, layout)`` arrays::

    lag == 1:  learn from E_t against the previous forward pass,
               then filter p_t and run the forward pass -> A_P(t)
    lag == 0:  filter p_t, forward -> A_P(t), then learn from E_t

with ``A_P = c . y`` and, if an error filter is configured, ``e = (T_R * E)``
instead of ``e = E``.  The kernels return ``A_P`` and leave a status code in
the state (``learner_status``); a non-finite return value means "look at the
status".  Nothing is allocated per tick.

Reading path of one tick (``lag=1``, scalar error): four files
----------------------------------------------------------------
::

    rtcldl/learner.py     ClosedLoopLearner.step        (type check, the compiled entry point:)
    kernels/learner.py    learner_step_borrowed(packed, x, E)   (its wrapper checks x; the state
                                                 and layout views of one buffer)
      (this file)           learner_tick(state, layout, x, E)   (refuses non-finite E / bad x)
                              _tick
                                _learn                   (error filter: sos_filter_step, peek;
                                                          learn; commit)
    kernels/network.py            _learn_stored          (back-propagation + update)
                                    _output_deltas    -> output_deltas
                                    _fused_bounds_ok     (can any layer overflow?  no: fused)
                                    _fused_step, per layer, top down
                                                      -> backprop_update_c; layer 0's update
                                                         is left to the forward pass
                                    [else: _hidden_deltas, network_apply: the plain order
                                     with exact divergence checks]
    kernels/primitives.py       _bank_advance (biquads.py) -> sos_bank_step
                                _forward (network.py) -> dense_update_forward (layer 0),
                                                         dense_forward -> activate_all
                                A_P = c . y             (this file)

The steps of a tick above the arithmetic (``_tick``, ``_learn``, ``_checked_tick``, the
walkers ``_forward``, ``network_learn_stored`` and ``_bank_advance``) are inlined
(``kernel(inline=True)``): as calls, each passed a dozen array structs and numba wrapped
every call in reference-count calls (no-ops on borrowed views, but calls), ~0.25 us of the
simulation net's 0.75 us batch tick (measured; the loop kernels below stay calls).

``primitives.py`` holds the arithmetic of one dense layer; ``network.py`` walks the layers;
this file sequences a tick.  ``python tests/test_reading_path.py``
lists every function one ``step`` reaches (every branch), file by file.
Beneath them lies the fenced layer, which a reader need not open to follow the
tick -- each name does what it says:

* ``layout.py`` -- the layout specification, and one kernel accessor per
  record kind returning borrowed views (``_learner_parts``/``_learner_arrays``,
  ``_bank_arrays``, ``_net_arrays``, ``_layer_arrays``, ``_layer_input``,
  ``_network_output``), plus the status codes and ``_input_status``;
* ``_intrinsics.py`` -- finiteness tests that survive the fastmath flags,
  borrowed views (``view1d``/``view2d``/``view1d_i64``), the eight-lane vectors
  of ``backprop_update_c``, ``pow2`` and the libm-free ``tanh_``: each with a
  scalar twin (``RTCLDL_SIMD=0``) and tested directly (``tests/test_intrinsics.py``);
* ``_unbox.py`` -- the step's borrowed argument types (``BORROWED_C``, ``CHECKED_A``: arrays
  unboxed without a MemInfo, ``x`` checked in the wrapper) and ``plain``, which turns them
  into the ordinary array types (``tests/test_unbox.py``);
* ``_jit.py`` -- the one decorator (``kernel``) and fastmath set;
* ``activations.py`` -- ``f`` and ``f'`` of a value or a layer (``activate_all``,
  ``activate_derivative``), calling nothing but ``tanh_``;
* ``biquads.py`` -- scipy's ``sosfilt`` recursion: one sample through a filter bank
  (``sos_bank_step``, or its delay line) and through the error filter (``sos_filter_step``).

Off the tick: ``filterbank.py`` (the FilterBank object's kernels),
``netapi.py`` (the Network object's checked entry points and the owned views
handed to Python, a learner's ``learner_parts`` among them), ``adjoint.py`` (the gradient-following tick).

A new kernel goes beside its peers: arithmetic on arrays in ``primitives.py`` (a recursion
of the filters in ``biquads.py``), a
walk over the layers in ``network.py``, a step of the tick here, an entry
point for an object's Python methods in ``filterbank.py``/``netapi.py``; it
reads the state only through the accessors and is decorated with ``kernel``.
"""
from __future__ import annotations

import math

from ._intrinsics import all_finite, isfinite, view1d, view2d
from ._jit import kernel
from ._unbox import plain
from .biquads import _bank_advance, sos_filter_step
from .layout import (
    BANK_KIND,
    BANK_NCH,
    ERR_E_NONFINITE,
    ERR_E_SHAPE,
    ERR_OUTPUT_NONFINITE,
    LRN_LAG,
    LRN_NOUT,
    LRN_NSEC,
    LS_ERROR_SLOT,
    LS_LEARNING,
    LS_STATUS,
    LS_TICKS,
    NS_HAS_FORWARD,
    OK,
    _bank_arrays,
    _input_status,
    _learner_arrays,
    _learner_parts,
    _net_arrays,
    _network_output,
    _packed_learner,
)
from .network import DEFERRED0, _forward, _learn_stored


@kernel
def learner_status(state, layout) -> int:
    """Code of the last divergence since the last ``learner_clear_status``.

    Parameters
    ----------
    state : (size,) float64
        The learner's state.
    layout : (n,) int64
        The learner's layout.

    Returns
    -------
    int
        ``ERR_DIVERGED + layer``, ``ERR_OUTPUT_NONFINITE``, or ``OK`` (0) if none.
    """
    return int(_learner_arrays(state, layout)[3][LS_STATUS])


@kernel
def learner_clear_status(state, layout):
    """Reset the status that ``learner_status`` reads to ``OK``.

    Parameters
    ----------
    state : (size,) float64
        The learner's state.
    layout : (n,) int64
        The learner's layout.
    """
    _learner_arrays(state, layout)[3][LS_STATUS] = OK


@kernel(inline=True)
def _set_status(state, layout, st):
    _learner_arrays(state, layout)[3][LS_STATUS] = st
    return math.nan


@kernel(inline=True)
def _learn(state, layout, net_state, net_layout, e, defer0) -> int:
    """Error filter (if any), then back-propagation and update; filter state is
    committed only when the update succeeds.  ``defer0``: as ``_learn_stored`` (the status
    ``DEFERRED0`` is a success)."""
    n_out = layout[LRN_NOUT]
    nsec = layout[LRN_NSEC]
    c, ef_coef, ef_state, scalars = _learner_arrays(state, layout)
    slot = _net_arrays(net_state, net_layout)[2]
    n_e = e.shape[0]
    if nsec > 0:
        for k in range(n_e):
            slot[k] = sos_filter_step(ef_coef, view2d(ef_state, 2 * nsec * k, nsec, 2), e[k],
                                      False)
    else:
        for k in range(n_e):
            slot[k] = e[k]
    if n_e == 1:
        for k in range(1, n_out):
            slot[k] = slot[0]
    learning = scalars[LS_LEARNING] != 0.0
    if learning and _net_arrays(net_state, net_layout)[0][NS_HAS_FORWARD] != 0.0:
        st = _learn_stored(net_state, net_layout, defer0)
        if st != OK and st != DEFERRED0:
            return st
    else:
        st = OK
    if nsec > 0:
        for k in range(n_e):
            sos_filter_step(ef_coef, view2d(ef_state, 2 * nsec * k, nsec, 2), e[k], True)
    return st


@kernel
def learner_check(state, layout, x, e) -> int:
    """Status of a tick's inputs without running it.

    Parameters
    ----------
    state : (size,) float64
        The learner's state (``ClosedLoopLearner.kernel_args[0]``).
    layout : (n,) int64
        The learner's layout (``ClosedLoopLearner.kernel_args[1]``).
    x : (m,) float64
        Predictors.
    e : (1,) or (n_out,) float64
        Closed-loop error.

    Returns
    -------
    int
        ``OK`` or the first problem (``ERR_X_SHAPE``, ``ERR_X_NONFINITE``,
        ``ERR_E_SHAPE``, ``ERR_E_NONFINITE``).
    """
    bank_layout = _learner_parts(state, layout)[1]
    st = _input_status(x, bank_layout[BANK_NCH])
    if st != OK:
        return st
    if e.shape[0] != 1 and e.shape[0] != layout[LRN_NOUT]:
        return ERR_E_SHAPE
    if not all_finite(e):
        return ERR_E_NONFINITE
    return OK


@kernel(inline=True)
def _tick(state, layout, x, e) -> float:
    """A tick on inputs already accepted by ``learner_check``."""
    bank_state, bank_layout, net_state, net_layout = _learner_parts(state, layout)
    c, ef_coef, ef_state, scalars = _learner_arrays(state, layout)
    lag1 = layout[LRN_LAG] == 1
    pending0 = False
    if lag1:
        # layer 0's weight update is left to the forward pass, which reads W^0 anyway
        st = _learn(state, layout, net_state, net_layout, e, True)
        if st == DEFERRED0:
            pending0 = True
        elif st != OK:
            return _set_status(state, layout, st)
    coef, zi, u = _bank_arrays(bank_state, bank_layout)
    _bank_advance(bank_layout[BANK_KIND], coef, zi, x, u)
    if _forward(net_state, net_layout, u, pending0) != OK:
        return _set_status(state, layout, ERR_OUTPUT_NONFINITE)
    y = _network_output(net_state, net_layout)
    a = 0.0
    for k in range(c.shape[0]):
        a += c[k] * y[k]
    if not lag1:
        st = _learn(state, layout, net_state, net_layout, e, False)
        if st != OK:
            return _set_status(state, layout, st)
    scalars[LS_TICKS] += 1.0
    return a


@kernel
def learner_tick(state, layout, x, error: float) -> float:
    """One control tick with a scalar closed-loop error (broadcast to every output).

    Parameters
    ----------
    state : (size,) float64
        The learner's state (``ClosedLoopLearner.kernel_args[0]``).
    layout : (n,) int64
        The learner's layout (``ClosedLoopLearner.kernel_args[1]``).
    x : (m,) float64
        Predictors ``p_t``.
    error : float
        Closed-loop error ``E_t``.

    Returns
    -------
    float
        ``A_P(t)``.  NaN means the tick did not complete: either its input was
        refused (nothing was written; ``learner_check`` says why) or the update
        diverged (``learner_status`` holds ``ERR_DIVERGED + layer``).
    """
    # Validate before the scratch slot is written: a refused call writes nothing.
    if not isfinite(error):
        return math.nan
    if _input_status(x, _learner_parts(state, layout)[1][BANK_NCH]) != OK:
        return math.nan
    e = view1d(_learner_arrays(state, layout)[3], LS_ERROR_SLOT, 1)
    e[0] = error
    return _tick(state, layout, x, e)


@kernel
def learner_step(packed, x, error: float) -> float:
    """``learner_tick`` on a learner's packed buffer ``[n, layout (n int64 entries), state]``.

    ``ClosedLoopLearner.step`` calls this: one array fewer to unbox per call from
    Python (an array argument costs numba a MemInfo allocation on every call).
    ``ClosedLoopLearner.kernel_args`` are the two views into that buffer.
    """
    state, layout = _packed_learner(packed)
    return learner_tick(state, layout, x, error)


@kernel
def learner_step_borrowed(packed, x, error: float) -> float:
    """``learner_step`` for the borrowed argument types of ``_unbox`` (``BORROWED_C``,
    ``CHECKED_A``): what ``ClosedLoopLearner.step`` calls, through its compiled entry point.
    Its wrapper unboxes both arrays without a MemInfo and refuses an ``x`` that is not a 1-D
    float64 vector; ``plain`` makes the rest the ordinary ``learner_step``."""
    state, layout = _packed_learner(plain(packed))
    return learner_tick(state, layout, plain(x), error)


@kernel
def learner_step_vec(packed, x, e) -> float:
    """``learner_tick_vec`` on a learner's packed buffer (see ``learner_step``)."""
    state, layout = _packed_learner(packed)
    return _checked_tick(state, layout, x, e)


@kernel(inline=True)
def _checked_tick(state, layout, x, e) -> float:
    # A refused input returns before anything is written, so the caller can
    # re-derive the reason with learner_check and the state is untouched.
    if learner_check(state, layout, x, e) != OK:
        return math.nan
    return _tick(state, layout, x, e)


@kernel
def learner_tick_vec(state, layout, x, e) -> float:
    """As ``learner_tick`` with one error per output.

    Parameters
    ----------
    state : (size,) float64
        The learner's state (``ClosedLoopLearner.kernel_args[0]``).
    layout : (n,) int64
        The learner's layout (``ClosedLoopLearner.kernel_args[1]``).
    x : (m,) float64
        Predictors ``p_t``.
    e : (1,) or (n_out,) float64
        Closed-loop error ``E_t``, one per output (length 1: broadcast).

    Returns
    -------
    float
        ``A_P(t)``, or NaN as for ``learner_tick``.
    """
    return _checked_tick(state, layout, x, e)


@kernel
def learner_run(state, layout, P, E, out) -> int:
    """Batch loop: ``out[t] = tick(P[t], E[t])`` for every row, inside njit.

    Parameters
    ----------
    state : (size,) float64
        The learner's state (``ClosedLoopLearner.kernel_args[0]``).
    layout : (n,) int64
        The learner's layout (``ClosedLoopLearner.kernel_args[1]``).
    P : (T, m) float64
        Predictors per tick.
    E : (T, 1) or (T, n_out) float64
        Closed-loop error per tick.
    out : (T,) float64
        Written: ``A_P`` per completed tick.

    Returns
    -------
    int
        Ticks completed; it stops at the first refused or diverging tick and
        leaves its status in the state.
    """
    for t in range(P.shape[0]):
        a = _checked_tick(state, layout, P[t], E[t])
        if not isfinite(a):
            return t
        out[t] = a
    return P.shape[0]

"""The walks over a network's layers that one tick runs: forward, back-propagation, update.

``_forward`` runs every layer's ``dense_forward``.  Learning starts with the
output deltas (``_output_deltas``) and then takes one of two paths:

* fused (the usual one, ``_fused_step``): the deltas of layer ``l-1`` are
  accumulated from ``W^l`` while ``W^l`` is updated, element by element
  (``backprop_update_c``), so each hidden weight matrix is read once; the same
  numbers bit for bit as the plain path;
* plain (``_hidden_deltas`` then ``network_apply``): every delta first, then
  every update, each layer's update checked before any is applied.

In a learner's tick (``lag=1``) the fused path leaves layer 0's weight update to the forward
pass that follows (``_learn_stored(..., defer0=True)``, then ``_forward(..., pending0=True)``):
the forward pass reads ``W^0`` anyway, so the update costs no pass of its own.

Every entry point returns an integer status (``layout.OK``, ``ERR_*``): input
problems are found before anything is written, and an update that would make a
weight non-finite is found before it is applied.

Divergence checks.  Updating a layer before the deltas of the layers below
exist is only allowed if no layer's update can diverge, so the fused step
first bounds every layer's update from the output deltas alone: with
``|f'| <= 1`` for every activation,
``sum_j |delta^{l-1}_j| <= n_{l-1} * max|W^l| * sum_k |delta^l_k|``.  If any
bound comes near overflow, the step falls back to the plain order and its
exact checks, so the divergence guarantee is the same on both paths.  That
chained bound is only a safety test.  The running bound of ``max|W|``
(``PAR_WBOUND``) grows by each layer's step bound computed from its *actual*
deltas, as on the plain path.  Adding the chained bound instead compounded
through the eleven layers of the robot net: layer 0's running bound passed
1e300 within 2000 ticks, after which every tick took the slow exact path.

Checked entry points for callers outside a tick (``network_forward``,
``network_learn``, ``network_run``) and the views handed to Python are in
``netapi.py``.
"""
from __future__ import annotations

from ._intrinsics import absmax, abssum, all_finite, isfinite
from ._jit import kernel
from .layout import (
    ERR_DIVERGED,
    ERR_E_NONFINITE,
    ERR_NO_FORWARD,
    ERR_OUTPUT_NONFINITE,
    LAY_ACT,
    LAY_BIAS,
    NET_NLAYERS,
    NET_PROP,
    NS_HAS_FORWARD,
    NS_UPDATES,
    OK,
    PAR_ETA,
    PAR_ETA_B,
    PAR_GAIN,
    PAR_STEP,
    PAR_WBOUND,
    PROP_BACKPROP,
    _layer_arrays,
    _layer_input,
    _layer_record,
    _net_arrays,
    _network_output,
)
from .primitives import (
    backprop_deltas,
    backprop_update_c,
    bias_update,
    dense_forward,
    dense_update,
    dense_update_forward,
    local_deltas,
    local_update,
    output_deltas,
)

# Updates whose worst case stays below this cannot overflow a float64 weight.
_SAFE = 1e300
# _learn_stored's "done, but layer 0's weight update is left to _forward" (not a layout status:
# it never leaves a tick).
DEFERRED0 = -1


# --- forward -------------------------------------------------------------------------------
@kernel(inline=True)
def _forward(state, layout, u, pending0) -> int:
    """``network_forward`` without the input check (``u`` has the right length).

    ``pending0``: layer 0's update was deferred (``_learn_stored(..., True)``); apply it
    here, in the same pass over ``W^0`` as the forward pass."""
    scalars, inp, err = _net_arrays(state, layout)
    first = 0
    if pending0:
        rec = _layer_record(layout, 0)
        W, b, s, y, d, par = _layer_arrays(state, layout, 0)
        dense_update_forward(W, inp, d, par[PAR_ETA], b, rec[LAY_BIAS] != 0, par[PAR_GAIN],
                             rec[LAY_ACT], u, s, y)
        first = 1
    for i in range(u.shape[0]):
        inp[i] = u[i]
    for l in range(first, layout[NET_NLAYERS]):
        rec = _layer_record(layout, l)
        W, b, s, y, d, par = _layer_arrays(state, layout, l)
        dense_forward(W, b, rec[LAY_BIAS] != 0, par[PAR_GAIN], rec[LAY_ACT],
                      _layer_input(state, layout, l), s, y)
    scalars[NS_HAS_FORWARD] = 1.0
    if not all_finite(_network_output(state, layout)):
        return ERR_OUTPUT_NONFINITE
    return OK


# --- learning: the start of every path, then the fused path -----------------------------
@kernel(inline=True)
def _output_deltas(state, layout):
    """The start of every learning path: check the error slot, then the output deltas.

    Returns ``(status, e_global)`` with ``e_global`` the mean output error.
    """
    scalars, inp, e = _net_arrays(state, layout)
    if scalars[NS_HAS_FORWARD] == 0.0:
        return ERR_NO_FORWARD, 0.0
    if not all_finite(e):
        return ERR_E_NONFINITE, 0.0
    e_global = 0.0
    for k in range(e.shape[0]):
        e_global += e[k]
    e_global /= e.shape[0]
    top = layout[NET_NLAYERS] - 1
    W, b, s, y, d, par = _layer_arrays(state, layout, top)
    output_deltas(e, _layer_record(layout, top)[LAY_ACT], s, y, d)
    return OK, e_global


@kernel(inline=True)
def _fused_bounds_ok(state, layout, e_global) -> bool:
    """True if no layer's update can overflow, bounded from the output deltas alone."""
    n_layers = layout[NET_NLAYERS]
    backprop = layout[NET_PROP] == PROP_BACKPROP
    W, b, s, y, d, par = _layer_arrays(state, layout, n_layers - 1)
    dsum = abssum(d)
    for l in range(n_layers - 1, -1, -1):
        W, b, s, y, d, par = _layer_arrays(state, layout, l)
        # PAR_STEP holds the input's scale until _fused_step replaces it with the step bound
        # (the plain path recomputes it): each input is summed once per update, not twice.
        par[PAR_STEP] = _input_scale(_layer_input(state, layout, l))
        step = _step_bound_scaled(par, par[PAR_STEP], dsum)
        if not (step <= _SAFE and par[PAR_WBOUND] + step <= _SAFE):
            return False
        n_below = W.shape[1]
        if backprop:
            dsum = n_below * par[PAR_WBOUND] * dsum
        else:
            dsum = n_below * abs(e_global) * W.shape[0] * par[PAR_WBOUND]
    return True


@kernel(inline=True)
def _fused_step(state, layout, e_global, defer0):
    n_layers = layout[NET_NLAYERS]
    backprop = layout[NET_PROP] == PROP_BACKPROP
    for l in range(n_layers - 1, -1, -1):
        W, b, s, y, d, par = _layer_arrays(state, layout, l)
        x = _layer_input(state, layout, l)
        # d is exact here (the layer above wrote it), so this is the plain path's bound;
        # _fused_bounds_ok left the input's scale in PAR_STEP.
        par[PAR_STEP] = _step_bound_scaled(par, par[PAR_STEP], abssum(d))
        if l > 0:
            W_, b_, s_, y_, d_, par_ = _layer_arrays(state, layout, l - 1)
            act = _layer_record(layout, l - 1)[LAY_ACT]
            if backprop:
                backprop_update_c(W, x, d, par[PAR_ETA], act, s_, y_, d_)
            else:
                local_update(W, x, d, par[PAR_ETA], e_global, act, s_, y_, d_)
        elif not defer0:
            dense_update(W, x, d, par[PAR_ETA])
        if _layer_record(layout, l)[LAY_BIAS] != 0 and par[PAR_ETA_B] != 0.0:
            bias_update(b, d, par[PAR_ETA_B])
        par[PAR_WBOUND] += par[PAR_STEP]
    _net_arrays(state, layout)[0][NS_UPDATES] += 1.0


@kernel(inline=True)
def network_learn_stored(state, layout) -> int:
    """Back-propagate the error already in the error slot and update every layer.

    Returns ``OK``, ``ERR_NO_FORWARD``, ``ERR_E_NONFINITE`` (nothing written)
    or ``ERR_DIVERGED + l`` (deltas written, weights unchanged).
    """
    return _learn_stored(state, layout, False)


@kernel(inline=True)
def _learn_stored(state, layout, defer0) -> int:
    """``network_learn_stored``; with ``defer0`` it may leave layer 0's weight update (not its
    bias's) to the next forward pass, and says so by returning ``DEFERRED0`` instead of ``OK``:
    the tick's next step is ``_forward(..., pending0=True)``, which reads ``W^0`` anyway."""
    st, e_global = _output_deltas(state, layout)
    if st != OK:
        return st
    if _fused_bounds_ok(state, layout, e_global):
        _fused_step(state, layout, e_global, defer0)
        return DEFERRED0 if defer0 else OK
    _hidden_deltas(state, layout, e_global)
    return network_apply(state, layout)


# --- the plain path and its exact divergence checks ---------------------------------------
@kernel
def _hidden_deltas(state, layout, e_global):
    """Deltas of every layer below the output, from the output deltas down."""
    n_layers = layout[NET_NLAYERS]
    backprop = layout[NET_PROP] == PROP_BACKPROP
    W, b, s, y, d, par = _layer_arrays(state, layout, n_layers - 1)
    for l in range(n_layers - 2, -1, -1):
        W_next = W
        d_next = d
        W, b, s, y, d, par = _layer_arrays(state, layout, l)
        act = _layer_record(layout, l)[LAY_ACT]
        if backprop:
            backprop_deltas(W_next, d_next, act, s, y, d)
        else:
            local_deltas(W_next, e_global, act, s, y, d)


@kernel
def network_propagate(state, layout) -> int:
    """Compute every layer's delta from the error field and the last forward pass.

    Parameters
    ----------
    state : (size,) float64
        The network's state (``Network.kernel_args[0]``).
    layout : (n,) int64
        The network's layout (``Network.kernel_args[1]``).

    Returns
    -------
    int
        ``OK``, ``ERR_NO_FORWARD`` or ``ERR_E_NONFINITE``.  Writes only the deltas.
    """
    st, e_global = _output_deltas(state, layout)
    if st == OK:
        _hidden_deltas(state, layout, e_global)
    return st


@kernel(inline=True)
def _input_scale(x) -> float:
    """``max(1, sum |x|)`` of a layer's input (NaN if ``x`` holds one)."""
    ax = abssum(x)
    return 1.0 if ax <= 1.0 else ax  # written so that a NaN survives (max() may drop it)


@kernel(inline=True)
def _step_bound_scaled(par, ax, dsum) -> float:
    """``_step_bound`` given the input's scale ``ax = _input_scale(x)`` (the fused path)."""
    return _bound_product(abs(par[PAR_ETA]) + abs(par[PAR_ETA_B]), dsum, ax)


@kernel(strict=True)
def _bound_product(eta: float, dsum: float, ax: float) -> float:
    """``(eta * dsum) * ax`` in this order (strict: no fastmath flag, kept when inlined).

    Regrouped as ``eta * (dsum * ax)`` it overflows where the bound does not, and for a
    layer with learning rate 0 gives ``0 * inf = NaN``: a refused update.  The grouping
    LLVM picks under ``reassoc`` changed with the inlining context (found by the tests)."""
    return (eta * dsum) * ax


@kernel(inline=True)
def _step_bound(par, x, dsum) -> float:
    """Upper bound of ``max |change|`` of any weight or bias of a layer this update (the
    plain path's exact checks rest on it, so its product is never regrouped)."""
    return _step_bound_scaled(par, _input_scale(x), dsum)


@kernel
def _update_is_finite(W, b, x, d, eta, eta_b) -> bool:
    n, m = W.shape
    for j in range(n):
        c = eta * d[j]
        for i in range(m):
            if not isfinite(W[j, i] + c * x[i]):
                return False
        if not isfinite(b[j] + eta_b * d[j]):
            return False
    return True


@kernel
def _tighten_and_check(W, b, x, d, par, step) -> bool:
    """The rare path of ``_layer_update_safe``: recompute ``max |W|``, then check exactly."""
    wmax = absmax(b)
    for j in range(W.shape[0]):
        wj = absmax(W[j])
        wmax = wj if not wj <= wmax else wmax
    par[PAR_WBOUND] = wmax
    if wmax + step <= _SAFE:
        return True
    return _update_is_finite(W, b, x, d, par[PAR_ETA], par[PAR_ETA_B])


@kernel(inline=True)
def _layer_update_safe(W, b, x, d, par) -> bool:
    """True if this layer's update keeps every weight finite.

    ``par[PAR_WBOUND]`` is a running upper bound of ``max |W|``, so the usual
    case costs O(n + m); only when that bound gets near overflow is it
    recomputed, and only then is the update checked element by element.
    """
    step = _step_bound(par, x, abssum(d))
    par[PAR_STEP] = step
    if not step <= _SAFE:  # NaN delta or input, or a hopeless step
        return False
    if par[PAR_WBOUND] + step <= _SAFE:
        return True
    return _tighten_and_check(W, b, x, d, par, step)


@kernel
def network_apply(state, layout) -> int:
    """Apply ``W^l += eta_l d^l (x) Lambda^(l-1)`` (and the bias update) to every layer.

    Parameters
    ----------
    state : (size,) float64
        The network's state (``Network.kernel_args[0]``).
    layout : (n,) int64
        The network's layout (``Network.kernel_args[1]``).

    Returns
    -------
    int
        ``OK``, or ``ERR_DIVERGED + l`` for the first layer whose update would
        make a weight non-finite; then no weight has changed (all layers are
        checked first).
    """
    n_layers = layout[NET_NLAYERS]
    for l in range(n_layers):
        W, b, s, y, d, par = _layer_arrays(state, layout, l)
        if not _layer_update_safe(W, b, _layer_input(state, layout, l), d, par):
            return ERR_DIVERGED + l
    for l in range(n_layers):
        W, b, s, y, d, par = _layer_arrays(state, layout, l)
        x = _layer_input(state, layout, l)
        dense_update(W, x, d, par[PAR_ETA])
        if _layer_record(layout, l)[LAY_BIAS] != 0 and par[PAR_ETA_B] != 0.0:
            bias_update(b, d, par[PAR_ETA_B])
        par[PAR_WBOUND] += par[PAR_STEP]
    _net_arrays(state, layout)[0][NS_UPDATES] += 1.0
    return OK

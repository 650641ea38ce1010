"""One learning step of a network: back-propagation fused with the weight update.

The plain order -- every delta first (``network_propagate``), then every
update (``network_apply``) -- reads each hidden weight matrix twice.  The
fused step reads it once: the deltas of layer ``l-1`` are accumulated from
``W^l`` while ``W^l`` is updated, element by element (``backprop_update_c``),
which gives the same numbers bit for bit.  Updating a layer before the
deltas of the layers below exist is only allowed if no layer's update can
diverge, so the fused step first bounds every layer's update from the output
deltas alone: with ``|f'| <= 1`` for every activation,
``sum_j |delta^{l-1}_j| <= n_{l-1} * max|W^l| * sum_k |delta^l_k|``.  If any
bound comes near overflow, the step falls back to the plain order and its
exact checks, so the divergence guarantee is the same on both paths.

That chained bound is only a safety test.  The running bound of ``max|W|``
(``PAR_WBOUND``) grows by each layer's step bound computed from its *actual*
deltas, as on the plain path.  Adding the chained bound instead compounded
through the eleven layers of the robot net: layer 0's running bound passed
1e300 within 2000 ticks, after which every tick took the slow exact path.
"""
from __future__ import annotations

from ._finite import abssum, all_finite
from ._jit import kernel
from .dense import backprop_update_c, bias_update, dense_update, local_update
from .layout import (
    ERR_E_NONFINITE,
    ERR_E_SHAPE,
    ERR_NO_FORWARD,
    LAY_ACT,
    LAY_BIAS,
    NET_NLAYERS,
    NET_NOUT,
    NET_PROP,
    NS_HAS_FORWARD,
    NS_UPDATES,
    OK,
    PAR_ETA,
    PAR_ETA_B,
    PAR_STEP,
    PAR_WBOUND,
    PROP_BACKPROP,
)
from .network import (
    _SAFE,
    _hidden_deltas,
    _input,
    _layer_arrays,
    _layer_record,
    _net_arrays,
    _output,
    _output_deltas,
    _step_bound,
    network_apply,
    network_forward,
)


@kernel(inline=True)
def _fused_bounds_ok(state, layout, e_global) -> bool:
    """True if no layer's update can overflow, bounded from the output deltas alone."""
    n_layers = layout[NET_NLAYERS]
    backprop = layout[NET_PROP] == PROP_BACKPROP
    W, b, s, y, d, par = _layer_arrays(state, layout, n_layers - 1)
    dsum = abssum(d)
    for l in range(n_layers - 1, -1, -1):
        W, b, s, y, d, par = _layer_arrays(state, layout, l)
        step = _step_bound(par, _input(state, layout, l), dsum)
        if not (step <= _SAFE and par[PAR_WBOUND] + step <= _SAFE):
            return False
        n_below = W.shape[1]
        if backprop:
            dsum = n_below * par[PAR_WBOUND] * dsum
        else:
            dsum = n_below * abs(e_global) * W.shape[0] * par[PAR_WBOUND]
    return True


@kernel(inline=True)
def _fused_step(state, layout, e_global):
    n_layers = layout[NET_NLAYERS]
    backprop = layout[NET_PROP] == PROP_BACKPROP
    for l in range(n_layers - 1, -1, -1):
        W, b, s, y, d, par = _layer_arrays(state, layout, l)
        x = _input(state, layout, l)
        # d is exact here (the layer above wrote it), so this is the plain path's bound.
        par[PAR_STEP] = _step_bound(par, x, abssum(d))
        if l > 0:
            W_, b_, s_, y_, d_, par_ = _layer_arrays(state, layout, l - 1)
            act = _layer_record(layout, l - 1)[LAY_ACT]
            if backprop:
                backprop_update_c(W, x, d, par[PAR_ETA], act, s_, y_, d_)
            else:
                local_update(W, x, d, par[PAR_ETA], e_global, act, s_, y_, d_)
        else:
            dense_update(W, x, d, par[PAR_ETA])
        if _layer_record(layout, l)[LAY_BIAS] != 0 and par[PAR_ETA_B] != 0.0:
            bias_update(b, d, par[PAR_ETA_B])
        par[PAR_WBOUND] += par[PAR_STEP]
    _net_arrays(state, layout)[0][NS_UPDATES] += 1.0


@kernel
def network_learn_stored(state, layout) -> int:
    """Back-propagate the error already in the error slot and update every layer.

    Returns ``OK``, ``ERR_NO_FORWARD``, ``ERR_E_NONFINITE`` (nothing written)
    or ``ERR_DIVERGED + l`` (deltas written, weights unchanged).
    """
    st, e_global = _output_deltas(state, layout)
    if st != OK:
        return st
    if _fused_bounds_ok(state, layout, e_global):
        _fused_step(state, layout, e_global)
        return OK
    _hidden_deltas(state, layout, e_global)
    return network_apply(state, layout)


@kernel
def network_learn(state, layout, e) -> int:
    """One learning step from the closed-loop error ``e`` against the last forward pass.

    Parameters
    ----------
    state : (size,) float64
        The network's state (``Network.kernel_args[0]``).
    layout : (n,) int64
        The network's layout (``Network.kernel_args[1]``).
    e : (1,) or (n_out,) float64
        The error; length 1 is broadcast to every output.

    Returns
    -------
    int
        ``OK``; ``ERR_E_SHAPE``, ``ERR_E_NONFINITE``, ``ERR_NO_FORWARD`` (nothing
        written); or ``ERR_DIVERGED + l`` (deltas written, weights unchanged).
    """
    n_out = layout[NET_NOUT]
    if e.shape[0] != 1 and e.shape[0] != n_out:
        return ERR_E_SHAPE
    if not all_finite(e):
        return ERR_E_NONFINITE
    if _net_arrays(state, layout)[0][NS_HAS_FORWARD] == 0.0:
        return ERR_NO_FORWARD
    slot = _net_arrays(state, layout)[2]
    for k in range(n_out):
        slot[k] = e[0] if e.shape[0] == 1 else e[k]
    return network_learn_stored(state, layout)


@kernel
def network_run(state, layout, U, E, Y) -> int:
    """Batch loop: for each row t, learn from ``E[t]`` (lag 1, skipped before the
    first forward pass), then forward ``U[t]`` into ``Y[t]``.

    Parameters
    ----------
    state : (size,) float64
        The network's state (``Network.kernel_args[0]``).
    layout : (n,) int64
        The network's layout (``Network.kernel_args[1]``).
    U : (T, n_inputs) float64
        Inputs.
    E : (T, 1) or (T, n_out) float64
        Errors.
    Y : (T, n_out) float64
        Written: the outputs.

    Returns
    -------
    int
        Rows completed; it stops at the first refused or diverging row.
    """
    for t in range(U.shape[0]):
        if _net_arrays(state, layout)[0][NS_HAS_FORWARD] != 0.0:
            if network_learn(state, layout, E[t]) != OK:
                return t
        if network_forward(state, layout, U[t]) != OK:
            return t
        Y[t, :] = _output(state, layout)
    return U.shape[0]

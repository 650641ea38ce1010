"""Network-level kernels on a Network's flat ``(state, layout)`` arrays.

Every entry point returns an integer status (``rtcldl.kernels.layout``):
input problems are detected before anything is written, and a weight update
that would produce a non-finite weight is detected before it is applied.
"""
from __future__ import annotations

from ._finite import absmax, abssum, all_finite, isfinite
from ._jit import kernel
from ._views import view1d, view2d
from .dense import (
    backprop_deltas,
    bias_update,
    dense_forward,
    dense_update,
    local_deltas,
    output_deltas,
)
from .layout import (
    ERR_DIVERGED,
    ERR_E_NONFINITE,
    ERR_NO_FORWARD,
    ERR_OUTPUT_NONFINITE,
    ERR_X_NONFINITE,
    ERR_X_SHAPE,
    LAY_ACT,
    LAY_BIAS,
    LAY_M,
    LAY_N,
    LAY_OFF_B,
    LAY_OFF_D,
    LAY_OFF_PAR,
    LAY_OFF_S,
    LAY_OFF_W,
    LAY_OFF_Y,
    LAYER_REC,
    NET_HDR,
    NET_NIN,
    NET_NLAYERS,
    NET_NOUT,
    NET_OFF_ERR,
    NET_OFF_INPUT,
    NET_OFF_SCALARS,
    NET_PROP,
    NS_HAS_FORWARD,
    NS_LEN,
    NS_UPDATES,
    OK,
    PAR_ETA,
    PAR_ETA_B,
    PAR_GAIN,
    PAR_LEN,
    PAR_STEP,
    PAR_WBOUND,
    PROP_BACKPROP,
)

# Updates whose worst case stays below this cannot overflow a float64 weight.
_SAFE = 1e300


# --- the accessors: the only readers of the NET and LAYER records ---------------------
@kernel
def _layer_record(layout, l):
    """Layer ``l``'s ``LAYER`` record (``LAY_*`` entries) inside a network layout."""
    return view1d(layout, NET_HDR + l * LAYER_REC, LAYER_REC)


@kernel
def _layer_arrays(state, layout, l):
    """Borrowed views ``(W, b, s, y, d, par)`` of layer ``l`` (kernel-internal)."""
    rec = _layer_record(layout, l)
    n = rec[LAY_N]
    return (view2d(state, rec[LAY_OFF_W], n, rec[LAY_M]),
            view1d(state, rec[LAY_OFF_B], n),
            view1d(state, rec[LAY_OFF_S], n),
            view1d(state, rec[LAY_OFF_Y], n),
            view1d(state, rec[LAY_OFF_D], n),
            view1d(state, rec[LAY_OFF_PAR], PAR_LEN))


@kernel
def _net_arrays(state, layout):
    """Borrowed views ``(scalars, input, error)`` of a network's header fields."""
    return (view1d(state, layout[NET_OFF_SCALARS], NS_LEN),
            view1d(state, layout[NET_OFF_INPUT], layout[NET_NIN]),
            view1d(state, layout[NET_OFF_ERR], layout[NET_NOUT]))


@kernel
def _input(state, layout, l):
    """Borrowed view of what layer ``l`` reads (the stored input, or ``y`` of ``l-1``)."""
    if l == 0:
        return _net_arrays(state, layout)[1]
    rec = _layer_record(layout, l - 1)
    return view1d(state, rec[LAY_OFF_Y], rec[LAY_N])


@kernel
def _output(state, layout):
    """Borrowed view of ``y`` of the last layer."""
    rec = _layer_record(layout, layout[NET_NLAYERS] - 1)
    return view1d(state, rec[LAY_OFF_Y], rec[LAY_N])


# --- owned views for callers outside the kernels (safe to keep) -------------------------
@kernel
def layer_views(state, layout, l):
    """Views of layer ``l``'s arrays inside a network's state.

    Parameters
    ----------
    state : (size,) float64
        The network's state (``Network.kernel_args[0]``).
    layout : (n,) int64
        The network's layout (``Network.kernel_args[1]``).
    l : int
        Layer index, ``0 <= l < n_layers`` (not checked).

    Returns
    -------
    W : (n_l, n_{l-1}) float64
    b, s, y, d : (n_l,) float64
        Bias, pre-activations and activations of the last forward pass, deltas of the last learn.
    par : (5,) float64
        ``[eta, eta_bias, gain, wbound, step]`` (``PAR_*``).

    All are views that own a reference to ``state``: safe to keep after the call.
    """
    rec = _layer_record(layout, l)
    n = rec[LAY_N]

    def cut(o, length):
        return state[o:o + length]

    return (cut(rec[LAY_OFF_W], n * rec[LAY_M]).reshape((n, rec[LAY_M])), cut(rec[LAY_OFF_B], n),
            cut(rec[LAY_OFF_S], n), cut(rec[LAY_OFF_Y], n), cut(rec[LAY_OFF_D], n),
            cut(rec[LAY_OFF_PAR], PAR_LEN))


@kernel
def layer_input(state, layout, l):
    """What layer ``l`` read in the last forward pass (a view, safe to keep).

    Parameters
    ----------
    state : (size,) float64
        The network's state.
    layout : (n,) int64
        The network's layout.
    l : int
        Layer index.

    Returns
    -------
    (n_{l-1},) float64
        The stored input ``u`` for ``l == 0``, else ``y`` of layer ``l-1``.
    """
    if l == 0:
        o = layout[NET_OFF_INPUT]
        return state[o:o + layout[NET_NIN]]
    return layer_views(state, layout, l - 1)[3]


@kernel
def network_output(state, layout):
    """The output ``y`` of the last forward pass.

    Parameters
    ----------
    state : (size,) float64
        The network's state.
    layout : (n,) int64
        The network's layout.

    Returns
    -------
    (n_out,) float64
        A view of the last layer's ``y`` (safe to keep).
    """
    return layer_views(state, layout, layout[NET_NLAYERS] - 1)[3]


@kernel
def network_error(state, layout):
    """The error slot that ``network_learn_stored`` reads.

    Parameters
    ----------
    state : (size,) float64
        The network's state.
    layout : (n,) int64
        The network's layout.

    Returns
    -------
    (n_out,) float64
        A view of the ``error`` field (safe to keep).
    """
    o = layout[NET_OFF_ERR]
    return state[o:o + layout[NET_NOUT]]


@kernel
def _forward(state, layout, u) -> int:
    """``network_forward`` without the input check (``u`` has the right length)."""
    scalars, inp, err = _net_arrays(state, layout)
    for i in range(u.shape[0]):
        inp[i] = u[i]
    for l in range(layout[NET_NLAYERS]):
        rec = _layer_record(layout, l)
        W, b, s, y, d, par = _layer_arrays(state, layout, l)
        dense_forward(W, b, rec[LAY_BIAS] != 0, par[PAR_GAIN], rec[LAY_ACT],
                      _input(state, layout, l), s, y)
    scalars[NS_HAS_FORWARD] = 1.0
    if not all_finite(_output(state, layout)):
        return ERR_OUTPUT_NONFINITE
    return OK


@kernel
def network_forward(state, layout, u) -> int:
    """Forward pass: copy ``u`` into the network's input field and compute every layer.

    Parameters
    ----------
    state : (size,) float64
        The network's state (``Network.kernel_args[0]``).
    layout : (n,) int64
        The network's layout (``Network.kernel_args[1]``).
    u : (n_inputs,) float64
        Input.

    Returns
    -------
    int
        ``OK``; ``ERR_X_SHAPE``/``ERR_X_NONFINITE`` (nothing written); or
        ``ERR_OUTPUT_NONFINITE`` (the pass ran but its output is not finite).
    """
    if u.shape[0] != layout[NET_NIN]:
        return ERR_X_SHAPE
    if not all_finite(u):
        return ERR_X_NONFINITE
    return _forward(state, layout, u)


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


@kernel(inline=True)
def _step_bound(par, x, dsum) -> float:
    """Upper bound of ``max |change|`` of any weight or bias of a layer this update."""
    ax = abssum(x)
    ax = 1.0 if ax <= 1.0 else ax  # written so that a NaN survives (max() may drop it)
    return (abs(par[PAR_ETA]) + abs(par[PAR_ETA_B])) * dsum * ax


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
        if not _layer_update_safe(W, b, _input(state, layout, l), d, par):
            return ERR_DIVERGED + l
    for l in range(n_layers):
        W, b, s, y, d, par = _layer_arrays(state, layout, l)
        x = _input(state, layout, l)
        dense_update(W, x, d, par[PAR_ETA])
        if _layer_record(layout, l)[LAY_BIAS] != 0 and par[PAR_ETA_B] != 0.0:
            bias_update(b, d, par[PAR_ETA_B])
        par[PAR_WBOUND] += par[PAR_STEP]
    _net_arrays(state, layout)[0][NS_UPDATES] += 1.0
    return OK

"""The network's checked entry points for callers outside a tick, and the views handed to Python.

``network_forward``, ``network_learn`` and ``network_run`` validate their
inputs (nothing is written on a refusal) and then run the walks of
``network.py``.  ``layer_views``, ``layer_input``, ``network_output``,
``network_error`` and ``learner_parts`` (a learner's bank and network inside its
state) return ordinary slices, which own a reference to the state and are safe
to keep (the borrowed twins in ``layout.py`` are not).
"""
from __future__ import annotations

from ._intrinsics import all_finite
from ._jit import kernel
from .layout import (
    ERR_E_NONFINITE,
    ERR_E_SHAPE,
    ERR_NO_FORWARD,
    LAY_M,
    LAY_N,
    LAY_OFF_B,
    LAY_OFF_D,
    LAY_OFF_PAR,
    LAY_OFF_S,
    LAY_OFF_W,
    LAY_OFF_Y,
    LRN_LEN_BANK,
    LRN_LEN_NET,
    LRN_LLEN_BANK,
    LRN_LLEN_NET,
    LRN_LOFF_BANK,
    LRN_LOFF_NET,
    LRN_OFF_BANK,
    LRN_OFF_NET,
    NET_NIN,
    NET_NLAYERS,
    NET_NOUT,
    NET_OFF_ERR,
    NET_OFF_INPUT,
    NS_HAS_FORWARD,
    OK,
    PAR_LEN,
    _input_status,
    _layer_record,
    _net_arrays,
    _network_output,
)
from .network import _forward, network_learn_stored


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
    st = _input_status(u, layout[NET_NIN])
    if st != OK:
        return st
    return _forward(state, layout, u, False)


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
        Y[t, :] = _network_output(state, layout)
    return U.shape[0]


@kernel
def learner_parts(state, layout):
    """The bank's and the network's own arrays inside a learner's.

    Parameters
    ----------
    state : (size,) float64
        The learner's state (``ClosedLoopLearner.kernel_args[0]``).
    layout : (n,) int64
        The learner's layout (``ClosedLoopLearner.kernel_args[1]``).

    Returns
    -------
    bank_state : (bank_size,) float64
    bank_layout : (7,) int64
    net_state : (net_size,) float64
    net_layout : (n_net,) int64
        Views (safe to keep) for the ``bank_*`` and ``network_*`` kernels.
    """
    ob, lb = layout[LRN_OFF_BANK], layout[LRN_LOFF_BANK]
    on, ln = layout[LRN_OFF_NET], layout[LRN_LOFF_NET]
    return (state[ob:ob + layout[LRN_LEN_BANK]], layout[lb:lb + layout[LRN_LLEN_BANK]],
            state[on:on + layout[LRN_LEN_NET]], layout[ln:ln + layout[LRN_LLEN_NET]])

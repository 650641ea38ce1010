"""Network kernels on a Network's flat ``(state, layout)`` arrays vs the NumPy twin.

Random nets of several sizes, every activation (also mixed per layer), bias on/off,
input gains, backprop and local propagation, scalar and per-output errors; 500
random ticks of forward + learn.  Tolerance: 1e-12 absolute on every s, y, delta
and weight (fastmath may reassociate the dot products; observed differences are
~1e-15).  Also: status codes leave the state untouched, the divergence guard
(hopeless step, running bound, element-wise check), and calls from a user's njit.
"""
from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from naive import (
    NaiveNet,
    assert_same,
    max_abs,
    naive_network_forward,
    naive_network_learn,
    naive_network_propagate,
    naive_network_run,
    snapshot,
)
from numba import njit

import rtcldl
from rtcldl import kernels as K
from rtcldl.kernels import layout as L

JIT = not numba.config.DISABLE_JIT
TICKS = 500
TOL = 1e-12

CONFIGS = [
    # n_in, sizes, activation, bias, gains, propagation, vector error
    (1, [1], "linear", False, None, "backprop", False),
    (5, [3], "relu", True, [0.5], "backprop", True),
    (12, [6, 4, 2], "tanh", True, [0.01, 1.0, 2.0], "backprop", True),
    (12, [6, 4, 2], "tanh", False, None, "local", True),
    (12, [6, 4, 2], "sigmoid_centered", True, 0.7, "local", False),
    (12, [5, 3], "sigmoid_centered", False, None, "backprop", False),
    (8, [7, 5, 3], ["relu", "tanh", "linear"], True, None, "backprop", False),
    (8, [7, 5, 3], ["linear", "sigmoid_centered", "relu"], False, [1.5, 0.5, 1.0], "local", True),
    (40, [12, 6, 1], "tanh", False, None, "backprop", False),
    (20, [11, 11, 11, 3], "tanh", True, None, "backprop", True),
]


def make_net(n_in, sizes, act, bias, gains, prop, seed=0, eta=0.02):
    net = rtcldl.Network(n_in, sizes, activation=act, learning_rate=eta, seed=seed,
                         init="uniform_symmetric", init_scale=1.0, bias=bias,
                         bias_learning_rate=0.01, input_gains=gains, propagation=prop)
    if bias:
        rng = np.random.default_rng(seed + 100)
        net.set_biases([rng.normal(size=n) * 0.5 for n in sizes])
    return net


def kernel_layers(net):
    state, layout = net.kernel_args
    return [K.layer_views(state, layout, l) for l in range(net.n_layers)]


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}-{c[5]}-b{int(c[3])}-v{int(c[6])}")
def test_forward_and_learn_500_ticks_vs_naive(cfg):
    n_in, sizes, act, bias, gains, prop, vec = cfg
    net = make_net(n_in, sizes, act, bias, gains, prop)
    nv = NaiveNet.from_network(net)
    state, layout = net.kernel_args
    views = kernel_layers(net)
    rng = np.random.default_rng(42)
    worst = 0.0
    for t in range(TICKS):
        u = rng.normal(size=n_in)
        assert K.network_forward(state, layout, u) == L.OK
        y_nv = naive_network_forward(nv, u)
        for l, (W, b, s, y, d, par) in enumerate(views):
            worst = max(worst, max_abs(s, nv.s[l]), max_abs(y, nv.y[l]))
        worst = max(worst, max_abs(K.network_output(state, layout), y_nv))
        e = rng.normal(size=sizes[-1] if vec else 1) * 0.5
        assert K.network_learn(state, layout, e) == L.OK
        naive_network_learn(nv, e)
        for l, (W, b, s, y, d, par) in enumerate(views):
            worst = max(worst, max_abs(d, nv.d[l]), max_abs(W, nv.W[l]), max_abs(b, nv.b[l]))
        assert worst <= TOL, f"tick {t}: {worst}"
    assert net.updates == TICKS
    # the nets really moved (so the comparison is not trivially of constants)
    assert max(np.max(np.abs(w - w0)) for w, w0 in zip(net.weights, net.initial_weights)) > 1e-3


@settings(max_examples=12, deadline=None, derandomize=True)
@given(n_in=st.integers(1, 9), sizes=st.lists(st.integers(1, 7), min_size=1, max_size=4),
       acts=st.lists(st.sampled_from(["tanh", "sigmoid_centered", "linear", "relu"]),
                     min_size=4, max_size=4),
       bias=st.booleans(), local=st.booleans(), vec=st.booleans(),
       gain=st.floats(0.1, 2.0), seed=st.integers(0, 2**16))
def test_random_architectures_vs_naive(n_in, sizes, acts, bias, local, vec, gain, seed):
    net = make_net(n_in, sizes, acts[:len(sizes)], bias, gain, "local" if local else "backprop",
                   seed=seed, eta=0.01)
    nv = NaiveNet.from_network(net)
    state, layout = net.kernel_args
    rng = np.random.default_rng(seed)
    for _ in range(40):
        u = rng.normal(size=n_in)
        assert K.network_forward(state, layout, u) == L.OK
        assert max_abs(K.network_output(state, layout), naive_network_forward(nv, u)) <= TOL
        e = rng.normal(size=sizes[-1] if vec else 1) * 0.3
        assert K.network_learn(state, layout, e) == L.OK
        naive_network_learn(nv, e)
    for W, Wn, d, dn in zip(net.weights, nv.W, net.internal_errors, nv.d):
        assert max_abs(W, Wn) <= TOL and max_abs(d, dn) <= TOL


def test_network_propagate_writes_only_deltas_and_apply_uses_them():
    net = make_net(12, [6, 4, 2], "tanh", True, [0.5, 1, 1], "backprop")
    nv = NaiveNet.from_network(net)
    state, layout = net.kernel_args
    rng = np.random.default_rng(1)
    u = rng.normal(size=12)
    K.network_forward(state, layout, u)
    naive_network_forward(nv, u)
    e = np.array([0.3, -0.2])
    K.network_error(state, layout)[:] = e
    before = state.copy()
    assert K.network_propagate(state, layout) == L.OK
    d_offsets = np.zeros(state.size, bool)
    for l in range(net.n_layers):
        rec = L.layer_record(layout, l)
        o, n = rec[L.LAY_OFF_D], rec[L.LAY_N]
        d_offsets[o:o + n] = True
    np.testing.assert_array_equal(state[~d_offsets], before[~d_offsets])
    want = naive_network_propagate(nv, e)
    for l, dl in enumerate(net.internal_errors):
        assert max_abs(dl, want[l]) <= TOL
    assert K.network_apply(state, layout) == L.OK
    naive_network_learn(nv, e)
    for W, Wn in zip(net.weights, nv.W):
        assert max_abs(W, Wn) <= TOL
    # layer_input: what each layer read
    np.testing.assert_array_equal(K.layer_input(state, layout, 0), u)
    np.testing.assert_array_equal(K.layer_input(state, layout, 1), net.layer_outputs[0])
    # network_learn_stored reads the error slot
    K.network_forward(state, layout, u)
    naive_network_forward(nv, u)
    K.network_error(state, layout)[:] = e
    assert K.network_learn_stored(state, layout) == L.OK
    naive_network_learn(nv, e)
    for W, Wn in zip(net.weights, nv.W):
        assert max_abs(W, Wn) <= TOL


@pytest.mark.parametrize("vec", [False, True])
def test_network_run_equals_repeated_kernels_bit_for_bit_and_naive(vec):
    T = 200 if JIT else 60
    a = make_net(12, [6, 4, 2], "tanh", True, None, "backprop", seed=5)
    b = make_net(12, [6, 4, 2], "tanh", True, None, "backprop", seed=5)
    nv = NaiveNet.from_network(a)
    rng = np.random.default_rng(3)
    U = rng.normal(size=(T, 12))
    E = rng.normal(size=(T, 2 if vec else 1)) * 0.3
    Y = np.full((T, 2), np.nan)
    sa, la = a.kernel_args
    assert K.network_run(sa, la, U, E, Y) == T
    sb, lb = b.kernel_args
    Y2 = np.empty((T, 2))
    for t in range(T):
        if t > 0:
            assert K.network_learn(sb, lb, E[t]) == L.OK
        assert K.network_forward(sb, lb, U[t]) == L.OK
        Y2[t] = K.network_output(sb, lb)
    assert Y.tobytes() == Y2.tobytes()
    assert sa.tobytes() == sb.tobytes()
    Yn = naive_network_run(nv, U, E)
    assert max_abs(Y, Yn) <= TOL
    assert a.updates == T - 1


def test_network_run_stops_at_the_first_bad_row():
    net = make_net(4, [3, 1], "tanh", False, None, "backprop")
    s, lay = net.kernel_args
    U = np.ones((5, 4))
    U[3, 2] = np.nan
    E = np.full((5, 1), 0.1)
    Y = np.zeros((5, 1))
    assert K.network_run(s, lay, U, E, Y) == 3
    assert net.updates == 3  # learnt at rows 1, 2 and 3 (then row 3's forward was refused)
    E[1, 0] = np.inf
    net2 = make_net(4, [3, 1], "tanh", False, None, "backprop")
    s2, l2 = net2.kernel_args
    assert K.network_run(s2, l2, np.ones((5, 4)), E, Y) == 1


# --- status codes: refused calls write nothing ------------------------------------------
def test_refused_kernel_calls_leave_state_untouched():
    net = make_net(6, [4, 2], "tanh", True, None, "backprop")
    state, layout = net.kernel_args
    before = snapshot(state)
    assert K.network_learn(state, layout, np.array([0.1])) == L.ERR_NO_FORWARD
    assert K.network_propagate(state, layout) == L.ERR_NO_FORWARD
    assert_same(before, snapshot(state))
    assert K.network_forward(state, layout, np.ones(5)) == L.ERR_X_SHAPE
    assert K.network_forward(state, layout, np.ones(7)) == L.ERR_X_SHAPE
    for bad in (np.nan, np.inf, -np.inf):
        u = np.ones(6)
        u[4] = bad
        assert K.network_forward(state, layout, u) == L.ERR_X_NONFINITE
    assert_same(before, snapshot(state))
    assert K.network_forward(state, layout, np.ones(6)) == L.OK
    before = snapshot(state)
    assert K.network_learn(state, layout, np.ones(3)) == L.ERR_E_SHAPE
    assert K.network_learn(state, layout, np.ones(0)) == L.ERR_E_SHAPE
    assert K.network_learn(state, layout, np.array([np.nan])) == L.ERR_E_NONFINITE
    assert K.network_learn(state, layout, np.array([0.0, -np.inf])) == L.ERR_E_NONFINITE
    assert_same(before, snapshot(state))


def test_forward_reports_nonfinite_output():
    net = make_net(2, [1], "linear", False, None, "backprop")
    net.set_weights([np.array([[1e308, 1e308]])])
    state, layout = net.kernel_args
    assert K.network_forward(state, layout, np.array([1.0, 1.0])) == L.ERR_OUTPUT_NONFINITE


# --- divergence guard ---------------------------------------------------------------------
def _guard_net():
    """tanh hidden layers (learning rate 0, small W^1 so that the hidden deltas stay finite),
    a linear output layer with learning rate 1e299 and a weight at the float64 maximum:
    only the output layer's update can overflow."""
    net = rtcldl.Network(3, [4, 2, 1], activation=["tanh", "tanh", "linear"],
                         learning_rate=[0.0, 0.0, 1e299], seed=1, init="uniform",
                         init_scale=[1.0, 0.1, 1.0])
    W = net.weights
    W[2][0, 0] = 1.7976931348623157e308
    W[2][0, 1] = 0.0
    net.set_weights(W)
    return net


def test_divergence_element_check_refuses_an_overflowing_update():
    net = _guard_net()
    state, layout = net.kernel_args
    assert K.network_forward(state, layout, np.array([1.0, 1.0, 1.0])) == L.OK
    y1 = net.layer_outputs[1]
    assert y1[0] > 1e-3   # so a positive error pushes W2[0,0] over the top
    W_before = snapshot(*net.weights, *net.biases)
    e = np.array([1.0])  # step bound 1e299 <= 1e300: passes the cheap test, not the exact one
    st = K.network_learn(state, layout, e)
    assert np.all(np.isfinite(np.concatenate(net.internal_errors)))
    assert_same(W_before, snapshot(*net.weights, *net.biases))
    assert st == L.ERR_DIVERGED + 2
    assert net.updates == 0


def test_divergence_element_check_accepts_a_finite_update_near_the_maximum():
    net = _guard_net()
    state, layout = net.kernel_args
    assert K.network_forward(state, layout, np.array([1.0, 1.0, 1.0])) == L.OK
    y1 = net.layer_outputs[1]
    W_before = net.weights
    # the same size of step downwards keeps every weight finite: it must be applied
    assert K.network_learn(state, layout, np.array([-1.0])) == L.OK
    np.testing.assert_array_equal(net.weights[2], W_before[2] - 1e299 * y1[None, :])
    np.testing.assert_array_equal(net.weights[0], W_before[0])  # learning rate 0
    assert net.updates == 1


def test_divergence_hopeless_step_is_refused_before_any_weight_changes():
    net = rtcldl.Network(3, [2, 1], activation="linear", learning_rate=0.5, seed=0)
    state, layout = net.kernel_args
    K.network_forward(state, layout, np.ones(3))
    W_before = snapshot(*net.weights)
    st = K.network_learn(state, layout, np.array([1e306]))
    assert st == L.ERR_DIVERGED + 0   # layer 0 is checked first
    assert_same(W_before, snapshot(*net.weights))


def test_running_weight_bound():
    """``par[WBOUND]`` stays an upper bound of max|W| over many updates; an inflated bound
    is recomputed from the weights (and the update still applied)."""
    net = make_net(6, [5, 3], "tanh", True, None, "backprop", eta=0.05)
    state, layout = net.kernel_args
    views = kernel_layers(net)
    rng = np.random.default_rng(0)
    for _ in range(TICKS // 5):
        K.network_forward(state, layout, rng.normal(size=6))
        bounds = [par[L.PAR_WBOUND] for *_, par in views]
        assert K.network_learn(state, layout, rng.normal(size=3)) == L.OK
        for (W, b, s, y, d, par), b0 in zip(views, bounds):
            assert par[L.PAR_WBOUND] >= max(np.max(np.abs(W)), np.max(np.abs(b)))
            assert par[L.PAR_WBOUND] == b0 + par[L.PAR_STEP]   # running, no recomputation
    # an inflated bound forces the O(n*m) recomputation
    W, b, s, y, d, par = views[1]
    par[L.PAR_WBOUND] = 1e301
    K.network_forward(state, layout, rng.normal(size=6))
    real = max(np.max(np.abs(W)), np.max(np.abs(b)))
    nv = NaiveNet.from_network(net)
    naive_network_forward(nv, K.layer_input(state, layout, 0).copy())
    e = rng.normal(size=3)
    assert K.network_learn(state, layout, e) == L.OK
    assert par[L.PAR_WBOUND] == real + par[L.PAR_STEP]
    naive_network_learn(nv, e)
    assert max_abs(W, nv.W[1]) <= TOL


# --- kernels from a user's own njit loop ------------------------------------------------------
@njit
def _user_net_loop(state, layout, U, E, Y, batch):
    if batch:
        return K.network_run(state, layout, U, E, Y), 0, 0.0, 0
    n_ok = 0
    for t in range(U.shape[0]):
        if t > 0:
            n_ok += K.network_learn(state, layout, E[t]) == 0
        K.network_forward(state, layout, U[t])
        Y[t, :] = K.network_output(state, layout)
    W, b, s, y, d, par = K.layer_views(state, layout, 0)
    st = K.network_propagate(state, layout)
    st += K.network_apply(state, layout)
    K.network_error(state, layout)[:] = 0.0
    st += K.network_learn_stored(state, layout)
    return n_ok, st, W[0, 0], K.layer_input(state, layout, 1).shape[0]




def test_network_kernels_from_user_njit():
    T = 50
    a = make_net(8, [5, 3], "tanh", False, None, "backprop", seed=2)
    b = make_net(8, [5, 3], "tanh", False, None, "backprop", seed=2)
    nv = NaiveNet.from_network(a)
    rng = np.random.default_rng(9)
    U = rng.normal(size=(T, 8))
    E = rng.normal(size=(T, 3)) * 0.2
    Y = np.empty((T, 3))
    n_ok, st, w00, n1 = _user_net_loop(*a.kernel_args, U, E, Y, False)
    assert n_ok == T - 1 and st == 0 and n1 == 5
    Yn = naive_network_run(nv, U, E)
    assert max_abs(Y, Yn) <= TOL
    # the extra propagate/apply used the last error, then learn_stored used a zero error
    naive_network_learn(nv, E[-1])
    naive_network_learn(nv, np.zeros(3))
    assert max_abs(a.weights[0], nv.W[0]) <= TOL and w00 == a.weights[0][0, 0]
    Y2 = np.empty((T, 3))
    assert _user_net_loop(*b.kernel_args, U, E, Y2, True)[0] == T
    assert max_abs(Y2, Y) == 0.0

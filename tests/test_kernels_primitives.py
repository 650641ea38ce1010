"""Primitive kernels (activations, dense layer pieces, filter-bank steps, biquad cascade)
against their plain-NumPy twins in ``naive.py``, called from Python and from a test's own njit.

Tolerances: the kernels are compiled with reassociating fastmath, so a dot product
may be summed in another order than ``W @ x``; sums are compared with a relative
tolerance of 1e-13 of the summed magnitudes (and <= 1e-12 absolute for O(1) data).
Element-wise work without sums (updates, output deltas, filter steps) must match to 1e-15.
"""
from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from naive import (
    ACT_NAMES,
    naive_activate,
    naive_activate_derivative,
    naive_backprop_deltas,
    naive_bias_update,
    naive_delay_bank_step,
    naive_dense_forward,
    naive_dense_update,
    naive_local_deltas,
    naive_output_deltas,
    naive_sos_bank_step,
    naive_sos_filter_step,
    ulp_diff,
)
from numba import njit

from rtcldl import kernels as K
from rtcldl.kernels import layout as L
from rtcldl.kernels.primitives import dense_update_forward

JIT = not numba.config.DISABLE_JIT

S_GRID = np.concatenate([
    [-np.inf, -1e308, -800.0, -709.5, -700.5, -699.5, -50.0, -20.5, -20.0, -19.5, -1.0, -1e-8,
     -1e-300, -0.0, 0.0, 1e-300, 1e-8, 0.3, 1.0, 19.5, 20.0, 20.5, 50.0, 700.0, 800.0, 1e308,
     np.inf],
    np.linspace(-25, 25, 1001),
])


def test_activation_codes_match_the_public_names():
    assert K.ACTIVATIONS == {"tanh": L.ACT_TANH, "sigmoid_centered": L.ACT_SIGMOID_CENTERED,
                             "linear": L.ACT_LINEAR, "relu": L.ACT_RELU}
    assert set(K.ACTIVATIONS) == set(ACT_NAMES)
    assert K.PROPAGATIONS == {"backprop": L.PROP_BACKPROP, "local": L.PROP_LOCAL}


@pytest.mark.parametrize("name", ACT_NAMES)
def test_activate_matches_naive(name):
    code = K.ACTIVATIONS[name]
    got = np.array([K.activate(code, float(s)) for s in S_GRID])
    want = naive_activate(name, S_GRID)
    if name in ("tanh", "sigmoid_centered"):
        assert np.all(np.isfinite(got))
        lim = 1.0 if name == "tanh" else 0.5
        assert K.activate(code, -np.inf) == -lim and K.activate(code, np.inf) == lim
        assert K.activate(code, -1e308) == -lim and K.activate(code, 1e308) == lim
    if name == "tanh":
        # rtcldl's own vectorisable tanh (kernels/_intrinsics.py): within 3 ulp of numpy's.
        assert ulp_diff(got, want) <= 3.0
    elif name == "sigmoid_centered":
        # exp may differ from NumPy's by an ulp (fastmath "afn"), and the subtraction of 0.5
        # cancels digits near s = 0: compare absolutely, 2 ulp of 0.5.
        np.testing.assert_allclose(got, want, rtol=0, atol=2 * np.spacing(0.5))
    else:
        np.testing.assert_array_equal(got, want)
    assert np.isnan(K.activate(code, float("nan"))) or name == "relu"


@pytest.mark.parametrize("name", ACT_NAMES)
def test_activate_derivative_matches_naive(name):
    code = K.ACTIVATIONS[name]
    s = S_GRID[np.isfinite(S_GRID)]
    y = np.array([K.activate(code, float(v)) for v in s])
    got = np.array([K.activate_derivative(code, float(a), float(b)) for a, b in zip(s, y)])
    want = naive_activate_derivative(name, s)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    assert np.all(got >= 0.0)
    if name in ("tanh", "sigmoid_centered"):
        # derivative at 0: 1 and 1/4
        assert K.activate_derivative(code, 0.0, 0.0) == (1.0 if name == "tanh" else 0.25)


def _rand_layer(rng, n, m):
    return rng.normal(size=(n, m)), rng.normal(size=n), rng.normal(size=m)


@pytest.mark.parametrize("n,m", [(1, 1), (3, 7), (12, 40), (11, 240)])
@pytest.mark.parametrize("name", ACT_NAMES)
@pytest.mark.parametrize("use_bias", [False, True])
def test_dense_forward(n, m, name, use_bias):
    rng = np.random.default_rng(n * 1000 + m)
    W, b, x = _rand_layer(rng, n, m)
    gain = 0.37
    s, y = np.full(n, np.nan), np.full(n, np.nan)
    K.dense_forward(W, b, use_bias, gain, K.ACTIVATIONS[name], x, s, y)
    s0, y0 = naive_dense_forward(W, b, use_bias, gain, name, x)
    scale = gain * (np.abs(W) @ np.abs(x)) + (np.abs(b) if use_bias else 0)
    assert np.all(np.abs(s - s0) <= 1e-13 * scale + 1e-300)
    assert np.max(np.abs(y - y0)) <= 1e-12


@pytest.mark.parametrize("n,m", [(1, 1), (3, 7), (5, 11), (12, 40), (11, 240)])
@pytest.mark.parametrize("name", ["tanh", "linear"])
@pytest.mark.parametrize("use_bias", [False, True])
def test_dense_update_forward_is_the_update_then_the_forward_pass(n, m, name, use_bias):
    """Layer 0's fused kernel: the weights of ``dense_update`` bit for bit, and the forward
    pass of the updated weights to the dot products' rounding."""
    rng = np.random.default_rng(n * 7 + m)
    W, b, x = _rand_layer(rng, n, m)
    x_old, d = rng.normal(size=m), rng.normal(size=n)
    code = K.ACTIVATIONS[name]
    W1 = W.copy()
    s, y = np.full(n, np.nan), np.full(n, np.nan)
    dense_update_forward(W1, x_old, d, 0.03, b, use_bias, 0.37, code, x, s, y)
    W2 = W.copy()
    K.dense_update(W2, x_old, d, 0.03)
    assert W1.tobytes() == W2.tobytes()
    s0, y0 = naive_dense_forward(W2, b, use_bias, 0.37, name, x)
    scale = 0.37 * (np.abs(W2) @ np.abs(x)) + (np.abs(b) if use_bias else 0)
    assert np.all(np.abs(s - s0) <= 1e-13 * scale + 1e-300)
    assert np.max(np.abs(y - y0)) <= 1e-12


@pytest.mark.parametrize("name", ACT_NAMES)
@pytest.mark.parametrize("n_e", [1, 4])
def test_output_deltas(name, n_e):
    rng = np.random.default_rng(5)
    s = rng.normal(size=4) * 2
    y = naive_activate(name, s)
    e = rng.normal(size=n_e)
    d = np.full(4, np.nan)
    K.output_deltas(e, K.ACTIVATIONS[name], s, y, d)
    np.testing.assert_allclose(d, naive_output_deltas(e, name, s), rtol=1e-15, atol=1e-300)
    if n_e == 1:  # broadcast: every output gets e[0]
        fp = naive_activate_derivative(name, s)
        np.testing.assert_allclose(d[fp > 0] / fp[fp > 0], e[0], rtol=1e-15)


@pytest.mark.parametrize("name", ACT_NAMES)
@pytest.mark.parametrize("n_next,n", [(1, 1), (2, 6), (6, 12), (11, 11)])
def test_backprop_and_local_deltas(name, n_next, n):
    rng = np.random.default_rng(n_next * 31 + n)
    W_next = rng.normal(size=(n_next, n))
    d_next = rng.normal(size=n_next)
    s = rng.normal(size=n) * 2
    y = naive_activate(name, s)
    code = K.ACTIVATIONS[name]
    d = np.full(n, np.nan)
    K.backprop_deltas(W_next, d_next, code, s, y, d)
    want = naive_backprop_deltas(W_next, d_next, name, s)
    scale = np.abs(W_next).T @ np.abs(d_next)
    assert np.all(np.abs(d - want) <= 1e-13 * scale + 1e-300)
    d = np.full(n, np.nan)
    K.local_deltas(W_next, 0.7, code, s, y, d)
    want = naive_local_deltas(W_next, 0.7, name, s)
    assert np.all(np.abs(d - want) <= 1e-13 * np.abs(W_next).sum(axis=0) + 1e-300)


@pytest.mark.parametrize("n_next,n", [(1, 1), (3, 11), (11, 11), (4, 8), (5, 17), (2, 40)])
@pytest.mark.parametrize("name,code", [("tanh", L.ACT_TANH), ("linear", L.ACT_LINEAR)])
def test_fused_backprop_update_kernels_match_the_twin_and_each_other(n_next, n, name, code):
    """backprop_update (any layout) and backprop_update_c (eight-lane vectors, C arrays):
    the deltas of the layer below from W before its update, then W += eta d_next x^T."""
    rng = np.random.default_rng(10 * n_next + n)
    W = rng.normal(size=(n_next, n))
    x, d_next, s = rng.normal(size=n), rng.normal(size=n_next), rng.normal(size=n)
    y = np.tanh(s) if name == "tanh" else s.copy()
    want_d = naive_backprop_deltas(W, d_next, name, s)
    want_W = naive_dense_update(W, x, d_next, 0.03)
    outs = []
    for fn, Wk in ((K.backprop_update, W.copy()), (K.backprop_update_c, W.copy()),
                   (K.backprop_update, np.asfortranarray(W))):
        d = np.full(n, np.nan)
        fn(Wk, x, d_next, 0.03, code, s, y, d)
        assert np.all(np.abs(d - want_d) <= 1e-13 * (np.abs(W).T @ np.abs(d_next)) + 1e-300)
        np.testing.assert_allclose(Wk, want_W, rtol=0, atol=1e-15)
        outs.append((d, np.ascontiguousarray(Wk)))
    for d, Wk in outs[1:]:  # the same numbers bit for bit, whichever kernel or layout
        np.testing.assert_array_equal(d, outs[0][0])
        np.testing.assert_array_equal(Wk, outs[0][1])
    # the vector kernel's full-width stores touch nothing outside its arrays
    buf = np.full(W.size + 16, 7.0)
    Wv = buf[8:8 + W.size].reshape(W.shape)
    Wv[:] = W
    K.backprop_update_c(Wv, x, d_next, 0.03, code, s, y, np.zeros(n))
    assert np.all(buf[:8] == 7.0) and np.all(buf[8 + W.size:] == 7.0)


@pytest.mark.parametrize("n,m", [(1, 1), (4, 9), (12, 40)])
def test_dense_update_and_bias_update(n, m):
    rng = np.random.default_rng(n + m)
    W, b, x = _rand_layer(rng, n, m)
    d = rng.normal(size=n)
    W1 = W.copy()
    K.dense_update(W1, x, d, 0.03)
    np.testing.assert_allclose(W1, naive_dense_update(W, x, d, 0.03), rtol=0, atol=1e-15)
    b1 = b.copy()
    K.bias_update(b1, d, 0.2)
    np.testing.assert_allclose(b1, naive_bias_update(b, d, 0.2), rtol=0, atol=1e-15)


def _bank_sos(rng, K_):
    sos = np.zeros((K_, 6))
    sos[:, 0] = rng.uniform(0.1, 1, K_)
    sos[:, 1] = rng.normal(size=K_) * 0.3
    sos[:, 2] = rng.normal(size=K_) * 0.3
    sos[:, 3] = 1.0
    r = rng.uniform(0.1, 0.9, K_)
    th = rng.uniform(0, np.pi, K_)
    sos[:, 4] = -2 * r * np.cos(th)
    sos[:, 5] = r * r
    return sos


@pytest.mark.parametrize("m,K_", [(1, 1), (3, 5), (8, 5)])
def test_sos_bank_step_500_ticks(m, K_):
    rng = np.random.default_rng(m * 10 + K_)
    sos = _bank_sos(rng, K_)
    zi = np.zeros((m * K_, 2))
    zn = np.zeros((m, K_, 2))
    out = np.empty(m * K_)
    worst = 0.0
    for _ in range(500):
        x = rng.normal(size=m)
        K.sos_bank_step(sos, zi, x, out)
        want, zn = naive_sos_bank_step(sos, zn, x)
        worst = max(worst, np.max(np.abs(out - want)), np.max(np.abs(zi - zn.reshape(-1, 2))))
    assert worst <= 1e-12


@pytest.mark.parametrize("m,K_", [(1, 1), (1, 4), (3, 5)])
def test_delay_bank_step(m, K_):
    rng = np.random.default_rng(7)
    taps = np.zeros(m * K_)
    X = rng.normal(size=(40, m))
    for t, x in enumerate(X):
        want = naive_delay_bank_step(taps, x)
        out = np.empty_like(taps)
        K.delay_bank_step(taps, x, out)       # separate output array
        np.testing.assert_array_equal(out, want)
        K.delay_bank_step(taps, x, taps)      # in place (what bank_step does)
        np.testing.assert_array_equal(taps, want)
        for k in range(K_):                    # the defining property
            expect = X[t - k] if t - k >= 0 else np.zeros(m)
            np.testing.assert_array_equal(taps.reshape(m, K_)[:, k], expect)


@pytest.mark.parametrize("nsec", [1, 3])
def test_sos_filter_step_commit_and_peek(nsec):
    rng = np.random.default_rng(nsec)
    sos = _bank_sos(rng, nsec)
    z = np.zeros((nsec, 2))
    zn = np.zeros((nsec, 2))
    for _ in range(500):
        x = float(rng.normal())
        before = z.copy()
        peek = K.sos_filter_step(sos, z, x, False)
        np.testing.assert_array_equal(z, before)           # commit=False writes nothing
        y = K.sos_filter_step(sos, z, x, True)
        want, zn = naive_sos_filter_step(sos, zn, x)
        assert peek == y
        assert abs(y - want) <= 1e-12
        assert np.max(np.abs(z - zn)) <= 1e-12
    from scipy.signal import sosfilt
    xs = rng.normal(size=200)
    z = np.zeros((nsec, 2))
    ys = np.array([K.sos_filter_step(sos, z, float(v), True) for v in xs])
    assert np.max(np.abs(ys - sosfilt(sos, xs))) <= 1e-12


# --- called from the user's own njit code -------------------------------------------
@njit
def _user_layer(W, b, x, e, eta):
    n = W.shape[0]
    s = np.empty(n)
    y = np.empty(n)
    d = np.empty(n)
    K.dense_forward(W, b, True, 1.0, 0, x, s, y)
    K.output_deltas(e, 0, s, y, d)
    K.dense_update(W, x, d, eta)
    K.bias_update(b, d, eta)
    t = 0.0
    for j in range(n):
        t += K.activate(1, s[j]) + K.activate_derivative(1, s[j], K.activate(1, s[j]))
    return s, y, d, t


@njit
def _user_filters(sos, zi, taps, z, x):
    out = np.empty(zi.shape[0])
    K.sos_bank_step(sos, zi, x, out)
    K.delay_bank_step(taps, x, taps)
    v = K.sos_filter_step(sos, z, x[0], True)
    return out, v


@njit
def _user_hidden(W_next, d_next, s, y):
    d1 = np.empty(s.shape[0])
    d2 = np.empty(s.shape[0])
    K.backprop_deltas(W_next, d_next, 3, s, y, d1)
    K.local_deltas(W_next, 0.5, 2, s, y, d2)
    return d1, d2


def test_primitives_from_user_njit():
    rng = np.random.default_rng(11)
    W, b, x = _rand_layer(rng, 4, 6)
    W0, b0 = W.copy(), b.copy()
    e = np.array([0.3])
    s, y, d, t = _user_layer(W, b, x, e, 0.1)
    s0, y0 = naive_dense_forward(W0, b0, True, 1.0, "tanh", x)
    d0 = naive_output_deltas(e, "tanh", s0)
    assert np.max(np.abs(s - s0)) <= 1e-12 and np.max(np.abs(y - y0)) <= 1e-12
    assert np.max(np.abs(d - d0)) <= 1e-12
    assert np.max(np.abs(W - naive_dense_update(W0, x, d0, 0.1))) <= 1e-12
    assert np.max(np.abs(b - naive_bias_update(b0, d0, 0.1))) <= 1e-12
    yy = naive_activate("sigmoid_centered", s0)
    assert abs(t - np.sum(yy + (0.5 + yy) * (0.5 - yy))) <= 1e-12

    sos = _bank_sos(rng, 3)
    zi = np.zeros((2 * 3, 2))
    taps = np.zeros(2 * 3)
    z = np.zeros((3, 2))
    xin = np.array([1.0, -2.0])
    out, v = _user_filters(sos, zi, taps, z, xin)
    want, _ = naive_sos_bank_step(sos, np.zeros((2, 3, 2)), xin)
    np.testing.assert_allclose(out, want, atol=1e-15)
    np.testing.assert_array_equal(taps, [1.0, 0, 0, -2.0, 0, 0])
    assert abs(v - naive_sos_filter_step(sos, np.zeros((3, 2)), 1.0)[0]) <= 1e-15

    W_next = rng.normal(size=(3, 5))
    d_next = rng.normal(size=3)
    s = rng.normal(size=5)
    d1, d2 = _user_hidden(W_next, d_next, s, naive_activate("relu", s))
    assert np.max(np.abs(d1 - naive_backprop_deltas(W_next, d_next, "relu", s))) <= 1e-12
    assert np.max(np.abs(d2 - naive_local_deltas(W_next, 0.5, "linear", s))) <= 1e-12


def test_fastmath_flags_keep_nan_inf_semantics():
    assert K.FASTMATH == frozenset({"nsz", "arcp", "contract", "afn", "reassoc"})
    assert "nnan" not in K.FASTMATH and "ninf" not in K.FASTMATH
    if JIT:
        for fn in (K.dense_forward, K.network_forward, K.learner_tick, K.bank_step):
            assert fn.targetoptions.get("fastmath") == set(K.FASTMATH)
            assert fn._cache.__class__.__name__ != "NullCache"  # cache=True


def test_tanh_dense_grid_within_3_ulp_and_exact_special_values():
    from rtcldl.kernels._intrinsics import tanh_
    x = np.concatenate([np.linspace(-30, 30, 60001), np.logspace(-300, 1.5, 3000),
                        -np.logspace(-300, 1.5, 3000), [-9.5301, 1e-320, 22.0, 44.0, 1e300]])
    got = np.array([tanh_(v) for v in x])
    want = np.tanh(x)
    assert ulp_diff(got, want) <= 3.0
    assert tanh_(0.0) == 0.0 and math.copysign(1.0, tanh_(-0.0)) == -1.0
    assert tanh_(np.inf) == 1.0 and tanh_(-np.inf) == -1.0 and math.isnan(tanh_(np.nan))
    assert np.all(got[x > 19.1] == 1.0) and np.all(got[x < -19.1] == -1.0)
    pos = np.linspace(0.0, 30.0, 3001)
    np.testing.assert_array_equal([tanh_(-v) for v in pos], [-tanh_(v) for v in pos])  # odd

"""Gradients: the propagated deltas are e * dy/ds and the weight change is eta * e * dy/dW,
both checked by central finite differences (relative error <= 1e-6) on nets with a linear
output.  The "local" mode is checked against its own formula (DESIGN §2)."""
from __future__ import annotations

import numpy as np
import pytest

import rtcldl

H = 1e-6


def _net(acts, sizes, n_in=5, seed=0, gains=None, prop="backprop"):
    net = rtcldl.Network(n_in, sizes, activation=acts, learning_rate=0.05, seed=seed,
                         init="uniform_symmetric", init_scale=0.8, bias=True,
                         bias_learning_rate=0.0, input_gains=gains, propagation=prop)
    rng = np.random.default_rng(seed + 50)
    net.set_biases([rng.normal(size=n) * 0.3 for n in sizes])
    return net


def _fd_bias(net, u, e):
    """e . dy/db^l (= e . dy/ds^l since s = g W x + b), per layer, by central differences."""
    base = net.biases
    out = []
    for l, b in enumerate(base):
        g = np.zeros_like(b)
        for j in range(b.size):
            vals = []
            for sgn in (1, -1):
                bb = [x.copy() for x in base]
                bb[l][j] += sgn * H
                net.set_biases(bb)
                vals.append(net.forward(u))
            g[j] = e @ (vals[0] - vals[1]) / (2 * H)
        out.append(g)
    net.set_biases(base)
    return out


def _fd_weights(net, u, e):
    base = net.weights
    out = []
    for l, W in enumerate(base):
        g = np.zeros_like(W)
        for idx in np.ndindex(W.shape):
            vals = []
            for sgn in (1, -1):
                ww = [x.copy() for x in base]
                ww[l][idx] += sgn * H
                net.set_weights(ww)
                vals.append(net.forward(u))
            g[idx] = e @ (vals[0] - vals[1]) / (2 * H)
        out.append(g)
    net.set_weights(base)
    return out


def _rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


CASES = [
    (["tanh", "linear"], [4, 1], None, False),
    (["tanh", "sigmoid_centered", "linear"], [6, 4, 1], None, False),
    (["sigmoid_centered", "tanh", "linear"], [5, 3, 2], [0.3, 1.0, 1.0], True),
    (["relu", "tanh", "linear"], [6, 4, 3], None, True),
]


@pytest.mark.parametrize("acts,sizes,gains,vec", CASES)
def test_backprop_deltas_and_update_equal_the_gradient(acts, sizes, gains, vec):
    net = _net(acts, sizes, gains=gains)
    rng = np.random.default_rng(len(sizes))
    u = rng.normal(size=5)
    e = rng.normal(size=sizes[-1]) if vec else np.array([0.7])
    e_full = e if vec else np.full(sizes[-1], e[0])
    fd_s = _fd_bias(net, u, e_full)
    fd_w = _fd_weights(net, u, e_full)
    if "relu" in acts:  # no pre-activation within reach of the kink
        net.forward(u)
        assert np.min(np.abs(net.pre_activations[0])) > 1e-3
    net.forward(u)
    W_before = net.weights
    net.learn(e if vec else 0.7)
    for l, (d, fd) in enumerate(zip(net.internal_errors, fd_s)):
        assert _rel(d, fd) <= 1e-6, (l, d, fd)
    g = [1.0] * len(sizes) if gains is None else gains
    for l, (W1, W0, fd) in enumerate(zip(net.weights, W_before, fd_w)):
        # dW = eta * e * dy/dW, except that the input gain g_l is not applied in the update
        assert _rel(W1 - W0, 0.05 * fd / g[l]) <= 1e-6, l


def test_scalar_error_is_broadcast_to_every_output():
    a = _net(["tanh", "linear"], [4, 3], seed=2)
    b = _net(["tanh", "linear"], [4, 3], seed=2)
    u = np.linspace(-1, 1, 5)
    a.forward(u)
    b.forward(u)
    a.learn(0.3)
    b.learn(np.full(3, 0.3))
    for wa, wb in zip(a.weights, b.weights):
        np.testing.assert_array_equal(wa, wb)


@pytest.mark.parametrize("vec", [False, True])
def test_local_mode_formula(vec):
    net = _net(["tanh", "sigmoid_centered", "tanh", "linear"], [6, 5, 4, 2], prop="local")
    rng = np.random.default_rng(1)
    u = rng.normal(size=5)
    e = rng.normal(size=2) if vec else np.array([0.4])
    net.forward(u)
    W = net.weights
    S = net.pre_activations
    Y = net.layer_outputs
    X = [u] + Y[:-1]
    net.learn(e if vec else 0.4)
    d = net.internal_errors
    e_full = e if vec else np.full(2, 0.4)
    e_bar = e_full.mean()
    fprime = {"tanh": lambda s: 1 - np.tanh(s) ** 2,
              "sigmoid_centered": lambda s: (lambda z: z * (1 - z))(1 / (1 + np.exp(-s))),
              "linear": lambda s: np.ones_like(s)}
    acts = net.activations
    np.testing.assert_allclose(d[-1], e_full * fprime[acts[-1]](S[-1]), rtol=1e-13)
    for l in range(len(W) - 1):
        want = fprime[acts[l]](S[l]) * e_bar * W[l + 1].sum(axis=0)
        np.testing.assert_allclose(d[l], want, rtol=1e-12, atol=1e-15)
    for l in range(len(W)):
        np.testing.assert_allclose(net.weights[l] - W[l], 0.05 * np.outer(d[l], X[l]),
                                   rtol=1e-10, atol=1e-16)
    # nothing compounds: the local deltas differ from back-propagated ones
    bp = _net(["tanh", "sigmoid_centered", "tanh", "linear"], [6, 5, 4, 2], prop="backprop")
    bp.forward(u)
    bp.learn(e if vec else 0.4)
    assert np.max(np.abs(bp.internal_errors[0] - d[0])) > 1e-6
    np.testing.assert_array_equal(bp.internal_errors[-1], d[-1])


def test_bias_learning():
    net = rtcldl.Network(3, [2, 1], activation="tanh", learning_rate=0.1, seed=0, bias=True,
                         bias_learning_rate=0.5)
    net.forward(np.ones(3))
    net.learn(0.2)
    for b, d in zip(net.biases, net.internal_errors):
        np.testing.assert_allclose(b, 0.5 * d, rtol=1e-15)
    frozen = rtcldl.Network(3, [2, 1], activation="tanh", learning_rate=0.1, seed=0, bias=True)
    frozen.forward(np.ones(3))
    frozen.learn(0.2)
    assert all(np.all(b == 0) for b in frozen.biases)   # bias learning off unless asked

"""Network: construction, initialisation, bad input (the error names the argument and all
state is left as it was), set_weights, weight_distance, determinism, divergence."""
from __future__ import annotations

import numpy as np
import pytest
from naive import assert_same, snapshot

from rtcldl import DivergenceError, Network


def full_snapshot(net):
    state, layout = net.kernel_args
    return snapshot(state, layout, *net.initial_weights)


@pytest.fixture()
def net():
    n = Network(4, [3, 2], activation="tanh", learning_rate=0.1, seed=3, bias=True,
                bias_learning_rate=0.1)
    n.forward(np.array([0.1, 0.2, -0.3, 0.4]))
    n.learn(0.2)
    n.forward(np.array([0.5, -0.2, 0.3, 0.1]))
    return n


# --- construction ---------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,exc,name", [
    (dict(activation="sigmoid"), ValueError, "activation"),
    (dict(activation=["tanh"]), ValueError, "activation"),
    (dict(activation=["tanh", "softmax"]), ValueError, r"activation\[1\]"),
    (dict(activation=3), TypeError, "activation"),
    (dict(init="glorot"), ValueError, "init"),
    (dict(init=None), TypeError, "init"),
    (dict(propagation="feedback_alignment"), ValueError, "propagation"),
    (dict(propagation=1), TypeError, "propagation"),
    (dict(learning_rate=float("nan")), ValueError, "learning_rate"),
    (dict(learning_rate=[0.1, float("inf")]), ValueError, r"learning_rate\[1\]"),
    (dict(learning_rate=[0.1, 0.1, 0.1]), ValueError, "learning_rate"),
    (dict(learning_rate="0.1"), TypeError, "learning_rate"),
    (dict(input_gains=[1.0]), ValueError, "input_gains"),
    (dict(input_gains=float("nan")), ValueError, "input_gains"),
    (dict(init_scale=[1.0]), ValueError, "init_scale"),
    (dict(bias=1), TypeError, "bias"),
    (dict(bias_learning_rate=float("inf")), ValueError, "bias_learning_rate"),
    (dict(seed=-1), ValueError, "seed"),
    (dict(seed=1.5), TypeError, "seed"),
    (dict(n_inputs=0), ValueError, "n_inputs"),
    (dict(n_inputs=2.0), TypeError, "n_inputs"),
    (dict(layer_sizes=[]), ValueError, "layer_sizes"),
    (dict(layer_sizes=[3, 0]), ValueError, r"layer_sizes\[1\]"),
    (dict(layer_sizes="32"), TypeError, "layer_sizes"),
    (dict(layer_sizes=3), TypeError, "layer_sizes"),
])
def test_bad_constructor_arguments(kwargs, exc, name):
    args = dict(n_inputs=4, layer_sizes=[3, 2])
    args.update(kwargs)
    with pytest.raises(exc, match=name):
        Network(**args)


def test_per_layer_settings_and_properties():
    net = Network(5, [4, 3, 2], activation=["relu", "tanh", "linear"],
                  learning_rate=[0.1, 0.2, 0.3], input_gains=[2.0, 1.0, 0.5], seed=0)
    assert net.activations == ["relu", "tanh", "linear"]
    assert net.learning_rate == [0.1, 0.2, 0.3]
    assert net.n_inputs == 5 and net.n_outputs == 2 and net.n_layers == 3
    assert net.layer_sizes == [4, 3, 2] and net.propagation == "backprop"
    assert [w.shape for w in net.weights] == [(4, 5), (3, 4), (2, 3)]
    u = np.linspace(-1, 1, 5)
    y = net.forward(u)
    W = net.weights
    h0 = np.maximum(2.0 * W[0] @ u, 0)
    h1 = np.tanh(W[1] @ h0)
    np.testing.assert_allclose(y, 0.5 * W[2] @ h1, rtol=1e-13)
    net.learning_rate = 0.05
    assert net.learning_rate == [0.05] * 3
    assert "Network(" in repr(net)


def test_initialisation_schemes():
    for init, check in [
        ("uniform", lambda W, s: np.all((W >= 0) & (W <= s)) and W.std() > 0),
        ("uniform_symmetric", lambda W, s: np.all(np.abs(W) <= s) and W.min() < 0 < W.max()),
        ("normal", lambda W, s: abs(W.std() / s - 1) < 0.2),
        ("ones", lambda W, s: np.all(W == 1.0)),
        ("zeros", lambda W, s: np.all(W == 0.0)),
    ]:
        net = Network(100, [50, 3], init=init, seed=1)
        for W in net.weights:
            assert check(W, 1.0 / np.sqrt(W.shape[1])), init   # default scale 1/sqrt(fan_in)
    net = Network(10, [4], init="uniform", init_scale=3.0, seed=1)
    assert net.weights[0].max() > 1.0 and net.weights[0].max() <= 3.0
    net = Network(10, [4, 2], init="ones", init_scale=[0.5, 2.0])
    assert np.all(net.weights[0] == 0.5) and np.all(net.weights[1] == 2.0)


# --- bad input to forward / learn ---------------------------------------------------------------
BAD_U = [
    (np.ones(3), ValueError), (np.ones(5), ValueError), (np.ones((4, 1)), ValueError),
    (np.array([0, np.nan, 0, 0]), ValueError), (np.array([0, 0, -np.inf, 0]), ValueError),
    (np.array(["a"] * 4), TypeError), (np.array([1, 2, 3, 4], dtype=object), TypeError),
    (np.ones(4, dtype=complex), TypeError), (np.ones(4, dtype=bool), TypeError),
    ("abcd", TypeError), ([[1, 2], [3]], ValueError), (None, TypeError),
]


@pytest.mark.parametrize("u,exc", BAD_U, ids=[str(i) for i in range(len(BAD_U))])
def test_bad_forward_input_leaves_state(net, u, exc):
    before = full_snapshot(net)
    with pytest.raises(exc, match=r"\bu\b"):
        net.forward(u)
    assert_same(before, full_snapshot(net))


BAD_E = [
    (float("nan"), ValueError), (float("inf"), ValueError), (np.float64(-np.inf), ValueError),
    (np.array([0.1, np.nan]), ValueError), (np.ones(3), ValueError), (np.ones(0), ValueError),
    ("0.1", TypeError), (1 + 2j, TypeError), (True, TypeError), (None, TypeError),
    (np.array([1 + 0j, 0]), TypeError), (np.array(["a", "b"]), TypeError),
    (np.array([True, False]), TypeError), (np.ones((2, 1)), TypeError),
]


@pytest.mark.parametrize("e,exc", BAD_E, ids=[str(i) for i in range(len(BAD_E))])
def test_bad_learn_error_leaves_state(net, e, exc):
    before = full_snapshot(net)
    with pytest.raises(exc, match="error"):
        net.learn(e)
    assert_same(before, full_snapshot(net))


def test_learn_before_forward():
    n = Network(3, [2], seed=0)
    before = full_snapshot(n)
    with pytest.raises(RuntimeError, match="forward"):
        n.learn(0.1)
    assert_same(before, full_snapshot(n))
    n.forward(np.ones(3))
    n.reset()
    with pytest.raises(RuntimeError, match="forward"):
        n.learn(0.1)


def test_error_accepts_numbers_and_arrays(net):
    for e in (0.1, 1, np.float32(0.1), np.array(0.1), np.array([0.1, -0.2]),
              np.array([1, 2], dtype=np.int64)):
        net.learn(e)
    assert net.updates == 1 + 6


# --- set_weights / set_biases / learning_rate -------------------------------------------------------
@pytest.mark.parametrize("make_bad,exc,name", [
    (lambda W: W[:1], ValueError, "weights"),
    (lambda W: W + [W[0]], ValueError, "weights"),
    (lambda W: (W[0], W[1]), None, None),   # a tuple is fine
    (lambda W: [W[0], W[1].T], ValueError, r"weights\[1\]"),
    (lambda W: [W[0], np.full_like(W[1], np.nan)], ValueError, r"weights\[1\]"),
    (lambda W: [W[0], np.where(W[1] > 0, np.inf, W[1])], ValueError, r"weights\[1\]"),
    (lambda W: [W[0], W[1].astype(complex)], TypeError, r"weights\[1\]"),
    (lambda W: [W[0], W[1].astype(str)], TypeError, r"weights\[1\]"),
    (lambda W: [W[0], W[1] > 0], TypeError, r"weights\[1\]"),
    (lambda W: [W[0], W[1].astype(object)], TypeError, r"weights\[1\]"),
    (lambda W: W[0], ValueError, "weights"),
])
def test_set_weights_is_all_or_nothing(net, make_bad, exc, name):
    W = [w + 0.5 for w in net.weights]   # a valid first layer that must not be written
    before = full_snapshot(net)
    if exc is None:
        net.set_weights(make_bad(W))
        np.testing.assert_array_equal(net.weights[1], W[1])
        return
    with pytest.raises(exc, match=name):
        net.set_weights(make_bad(W))
    assert_same(before, full_snapshot(net))


def test_set_weights_and_initial_weights(net):
    W = [np.full_like(w, 0.25) for w in net.weights]
    W0 = net.initial_weights
    net.set_weights(W)
    for a, b in zip(net.initial_weights, W0):
        np.testing.assert_array_equal(a, b)
    W[0][0, 0] = 99.0                      # the network keeps its own copy
    assert net.weights[0][0, 0] == 0.25
    net.set_weights(W, as_initial=True)
    np.testing.assert_array_equal(net.initial_weights[0], W[0])
    np.testing.assert_array_equal(net.weight_distance(), [0.0, 0.0])


def test_set_biases_checks(net):
    before = full_snapshot(net)
    with pytest.raises(ValueError, match=r"biases\[0\]"):
        net.set_biases([np.array([np.nan, 0, 0]), np.zeros(2)])
    with pytest.raises(ValueError, match=r"biases\[1\]"):
        net.set_biases([np.zeros(3), np.zeros(3)])
    assert_same(before, full_snapshot(net))
    nob = Network(3, [2], seed=0)
    with pytest.raises(ValueError, match="bias"):
        nob.set_biases([np.zeros(2)])


def test_bad_learning_rate_assignment(net):
    before = full_snapshot(net)
    for bad, exc in ((float("nan"), ValueError), ([0.1], ValueError), ("x", TypeError),
                     ([0.1, float("inf")], ValueError)):
        with pytest.raises(exc, match="learning_rate"):
            net.learning_rate = bad
    assert_same(before, full_snapshot(net))


def test_weight_distance():
    net = Network(4, [3, 2], seed=0, learning_rate=0.3)
    np.testing.assert_array_equal(net.weight_distance(), [0.0, 0.0])
    W0 = net.weights
    net.forward(np.ones(4))
    net.learn(0.5)
    want = [np.linalg.norm(w - w0) / np.linalg.norm(w0) for w, w0 in zip(net.weights, W0)]
    np.testing.assert_allclose(net.weight_distance(), want, rtol=1e-14)
    assert np.all(net.weight_distance() > 0)
    z = Network(4, [3, 2], init="zeros", activation="linear", learning_rate=0.3)
    z.set_weights([np.ones((3, 4)), np.ones((2, 3))])
    np.testing.assert_allclose(z.weight_distance(), [np.sqrt(12), np.sqrt(6)])  # absolute


# --- determinism ------------------------------------------------------------------------------------
def _train(seed, between=None):
    net = Network(6, [5, 4, 2], activation="tanh", learning_rate=0.05, seed=seed,
                  init="uniform_symmetric")
    if between is not None:
        between()
    rng = np.random.default_rng(77)
    ys = []
    for _ in range(100):
        ys.append(net.forward(rng.normal(size=6)))
        net.learn(rng.normal(size=2))
    return np.array(ys), net.weights


@pytest.fixture()
def keep_global_rng():
    state = np.random.get_state()
    yield
    np.random.set_state(state)


def test_same_seed_same_run_bit_for_bit(keep_global_rng):
    y1, w1 = _train(5)
    y2, w2 = _train(5, between=lambda: (Network(6, [5, 4, 2], seed=5), Network(10, [3], seed=1),
                                        np.random.random(10), np.random.seed(3)))
    assert y1.tobytes() == y2.tobytes()
    assert all(a.tobytes() == b.tobytes() for a, b in zip(w1, w2))
    y3, w3 = _train(6)
    assert not np.array_equal(w1[0], w3[0]) and not np.array_equal(y1, y3)


def test_generator_is_per_instance_and_global_rng_untouched(keep_global_rng):
    np.random.seed(123)
    state = np.random.get_state()
    a = Network(8, [7, 3], seed=9)
    Network(8, [7, 3], seed=10)
    Network(8, [7, 3])             # seed None: from fresh entropy, still not the global RNG
    b = Network(8, [7, 3], seed=9)
    after = np.random.get_state()
    assert state[0] == after[0] and np.array_equal(state[1], after[1]) and state[2:] == after[2:]
    for wa, wb in zip(a.weights, b.weights):
        assert wa.tobytes() == wb.tobytes()
    assert isinstance(a._rng, np.random.Generator) and a._rng is not b._rng
    c, d = Network(8, [7, 3]), Network(8, [7, 3])
    assert not np.array_equal(c.weights[0], d.weights[0])


# --- divergence -----------------------------------------------------------------------------------
def test_divergence_error_hopeless_step(net):
    lin = Network(3, [2, 1], activation="linear", learning_rate=0.5, seed=0)
    lin.forward(np.ones(3))
    lin.learn(0.1)
    lin.forward(np.ones(3))
    before = snapshot(*lin.weights, *lin.biases, *lin.initial_weights)
    with pytest.raises(DivergenceError) as info:
        lin.learn(1e306)
    assert info.value.layer == 0 and info.value.step == 1
    assert "layer 0" in str(info.value)
    assert isinstance(info.value, RuntimeError)
    assert_same(before, snapshot(*lin.weights, *lin.biases, *lin.initial_weights))
    assert lin.updates == 1
    lin.learn(0.1)          # still usable
    assert lin.updates == 2


def test_divergence_error_huge_learning_rate():
    n = Network(3, [2, 1], activation=["tanh", "linear"], learning_rate=[0.1, 1e300], seed=1)
    n.forward(np.ones(3))
    before = snapshot(*n.weights)
    with pytest.raises(DivergenceError) as info:
        n.learn(50.0)
    assert info.value.layer == 1 and info.value.step == 0
    assert_same(before, snapshot(*n.weights))


def test_divergence_error_weights_near_overflow():
    n = Network(3, [4, 2, 1], activation=["tanh", "tanh", "linear"],
                learning_rate=[0.0, 0.0, 1e299], seed=1, init="uniform",
                init_scale=[1.0, 0.1, 1.0])
    W = n.weights
    W[2][0, :] = [1.7976931348623157e308, 0.0]
    n.set_weights(W)
    n.forward(np.ones(3))
    before = snapshot(*n.weights)
    try:
        with pytest.raises(DivergenceError) as info:
            n.learn(1.0)
        assert info.value.layer == 2
    finally:
        assert_same(before, snapshot(*n.weights))


def test_forward_overflow_raises_divergence_error():
    n = Network(2, [1], activation="linear", seed=0)
    n.set_weights([np.array([[1e308, 1e308]])])
    with pytest.raises(DivergenceError) as info:
        n.forward(np.array([1.0, 1.0]))
    assert info.value.layer is None

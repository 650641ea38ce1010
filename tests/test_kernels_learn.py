"""The fused learning step equals propagate-then-apply bit for bit, and falls back safely."""
import numpy as np
import pytest

import rtcldl
from rtcldl import kernels as K
from rtcldl.kernels import layout as L


def _pair(prop, sizes=(5, 4, 3), acts="tanh", bias=True, seed=3):
    nets = [rtcldl.Network(6, list(sizes), activation=acts, learning_rate=[0.05, 0.02, 0.1],
                           seed=seed, init="uniform_symmetric", bias=bias, bias_learning_rate=0.01,
                           propagation=prop) for _ in range(2)]
    return nets


@pytest.mark.parametrize("prop", ["backprop", "local"])
@pytest.mark.parametrize("vector", [False, True])
def test_fused_step_equals_propagate_then_apply(prop, vector):
    fused, plain = _pair(prop, acts=["tanh", "sigmoid_centered", "linear"])
    rng = np.random.default_rng(0)
    for _ in range(200):
        u = rng.normal(size=6)
        e = rng.normal(size=3) * 0.1 if vector else rng.normal(size=1) * 0.1
        for net in (fused, plain):
            assert K.network_forward(*net.kernel_args, u) == L.OK
        assert K.network_learn(*fused.kernel_args, e) == L.OK
        s, lay = plain.kernel_args
        K.network_error(s, lay)[:] = e if vector else e[0]
        assert K.network_propagate(s, lay) == L.OK
        assert K.network_apply(s, lay) == L.OK
    # the same numbers bit for bit: weights, biases, deltas, activations, counters ...
    s_f, s_p = fused.kernel_args[0].copy(), plain.kernel_args[0].copy()
    bounds = []
    for l in range(3):
        off = int(L.layer_record(lay, l)[L.LAY_OFF_PAR])
        bounds.append((s_f[off + L.PAR_WBOUND], s_p[off + L.PAR_WBOUND]))
        s_f[off + L.PAR_WBOUND:off + L.PAR_LEN] = 0.0
        s_p[off + L.PAR_WBOUND:off + L.PAR_LEN] = 0.0
    np.testing.assert_array_equal(s_f, s_p)
    assert fused.updates == 200
    # ... and the running bounds of max|W| too (both paths add the step bound of the
    # actual deltas); they must bound the weights
    for (bf, bp), W, b in zip(bounds, fused.weights, fused.biases):
        assert bf == bp >= max(np.max(np.abs(W)), np.max(np.abs(b)))


def test_running_weight_bound_does_not_compound_through_a_deep_net():
    """Regression: the fused step once added its chained safety bound to the running
    bound of max|W|; through 12 layers that compounded past 1e300 within 2000 ticks,
    and from then on every tick fell back to the slow exact path."""
    bank = rtcldl.FilterBank(8, 5, 5, 10, q=0.51)
    net = rtcldl.Network(bank.n_outputs, [11] * 11 + [3], learning_rate=1e-3, seed=0,
                         init="uniform_symmetric")
    learner = rtcldl.ClosedLoopLearner(bank, net, output_weights=[1.0, 3.0, 5.0])
    rng = np.random.default_rng(1)
    learner.run(0.1 * rng.normal(size=(3000, 8)), 0.01 * rng.normal(size=3000))
    s, lay = net.kernel_args
    for l, (W, b) in enumerate(zip(net.weights, net.biases)):
        off = int(L.layer_record(lay, l)[L.LAY_OFF_PAR])
        wmax = max(np.max(np.abs(W)), np.max(np.abs(b), initial=0.0))
        assert wmax <= s[off + L.PAR_WBOUND] <= 2.0 * wmax, l


def test_large_hidden_weights_take_the_exact_path_and_still_learn():
    """A bound near overflow (weights ~1e298) makes the fused step fall back; the update is
    finite, so the plain path must apply it, with the same result as propagate + apply."""
    fused, plain = _pair("backprop", bias=False)
    for net in (fused, plain):
        W = net.weights
        W[1][:] = 1e298  # hidden weights so large that the chained bound passes 1e300
        net.set_weights(W)
    u = np.full(6, 0.1)
    for net in (fused, plain):
        K.network_forward(*net.kernel_args, u)
    e = np.array([1e-3])
    assert K.network_learn(*fused.kernel_args, e) == L.OK
    s, lay = plain.kernel_args
    K.network_error(s, lay)[:] = e[0]
    K.network_propagate(s, lay)
    assert K.network_apply(s, lay) == L.OK
    np.testing.assert_array_equal(fused.weights[0], plain.weights[0])
    np.testing.assert_array_equal(fused.weights[2], plain.weights[2])
    assert not np.array_equal(fused.weights[2], fused.initial_weights[2])
    assert all(np.all(np.isfinite(w)) for w in fused.weights)

"""DESIGN.md §2's published reference vector (the reference library's unit test), to 1e-9."""
from __future__ import annotations

import numpy as np
import pytest

import rtcldl


@pytest.fixture()
def ref_net():
    return rtcldl.Network(4, [3, 2, 1], activation="sigmoid_centered", learning_rate=0.1,
                          init="ones", input_gains=[0.01, 1, 1], bias=False)


def test_published_reference_vector(ref_net):
    net = ref_net
    y = net.forward(np.array([4.0, 3.0, 2.0, 1.0]))
    outs = net.layer_outputs
    np.testing.assert_allclose(outs[0], 0.0249791875, rtol=0, atol=1e-9)
    np.testing.assert_allclose(outs[1], 0.0187256284, rtol=0, atol=1e-9)
    np.testing.assert_allclose(outs[2], 0.00936172, rtol=0, atol=1e-9)
    assert y.shape == (1,) and abs(y[0] - 0.00936172) <= 1e-9
    net.learn(0.1)
    d0, d1, d2 = net.internal_errors
    np.testing.assert_allclose(d2, 0.0249912358, rtol=0, atol=1e-9)
    np.testing.assert_allclose(d1, 0.0062390458, rtol=0, atol=1e-9)
    np.testing.assert_allclose(d0, 0.0031117371, rtol=0, atol=1e-9)
    W0, W1, W2 = net.weights
    assert abs(W0[0, 0] - 1.0012446948) <= 1e-9
    assert abs(W0[0, 1] - 1.0009335211) <= 1e-9
    assert abs(W1[0, 0] - 1.0000155846) <= 1e-9
    assert abs(W2[0, 0] - 1.0000467977) <= 1e-9
    # the gain g_0 = 0.01 is not applied in the update: dW0 = eta * d0 (x) u
    np.testing.assert_allclose(W0 - 1.0, 0.1 * np.outer(d0, [4, 3, 2, 1]), rtol=1e-12)
    assert net.updates == 1


def test_reference_vector_through_the_learner_with_lag_0():
    """The same numbers from a ClosedLoopLearner: a 1-tap delay line passes u through."""
    bank = rtcldl.FilterBank.delay_line(4, 1)
    net = rtcldl.Network(4, [3, 2, 1], activation="sigmoid_centered", learning_rate=0.1,
                         init="ones", input_gains=[0.01, 1, 1])
    lrn = rtcldl.ClosedLoopLearner(bank, net, lag=0)
    a = lrn.step(np.array([4.0, 3.0, 2.0, 1.0]), 0.1)
    assert abs(a - 0.00936172) <= 1e-9
    W0, W1, W2 = net.weights
    assert abs(W0[0, 1] - 1.0009335211) <= 1e-9
    assert abs(W2[0, 0] - 1.0000467977) <= 1e-9

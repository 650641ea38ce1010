"""FilterBank: design (DESIGN §3 golden values), filtering vs scipy.signal.sosfilt, delay
lines, user SOS, the impulse-response length, and every bad input (state untouched)."""
from __future__ import annotations

import numpy as np
import pytest
from naive import (
    NaiveBank,
    assert_same,
    impulse_duration_above,
    naive_bank_frequencies,
    naive_bank_run,
    naive_lowpass_coeffs,
    snapshot,
)
from scipy.signal import sosfilt

import rtcldl
from rtcldl import FilterBank, bank_frequencies, lowpass_sos

GOLDEN = [  # f, a1, a2, b0 (Q = 0.51, T 3..10, K = 5)
    (0.100000, -1.071933, 0.291709, 0.219776),
    (0.158333, -0.739690, 0.142180, 0.402490),
    (0.216667, -0.507662, 0.069299, 0.561637),
    (0.275000, -0.346466, 0.033776, 0.687311),
    (0.333333, -0.235068, 0.016463, 0.781395),
]


@pytest.fixture(scope="module")
def design_bank():
    return FilterBank(n_channels=8, n_filters=5, min_period=3, max_period=10, q=0.51)


def test_golden_coefficients(design_bank):
    sos = design_bank.sos
    assert sos.shape == (5, 6)
    np.testing.assert_allclose(design_bank.frequencies, [g[0] for g in GOLDEN], atol=1e-6)
    for row, (f, a1, a2, b0) in zip(sos, GOLDEN):
        assert abs(row[4] - a1) <= 1e-6 and abs(row[5] - a2) <= 1e-6 and abs(row[0] - b0) <= 1e-6
        np.testing.assert_array_equal(row[[1, 2, 3]], [0.0, 0.0, 1.0])
        assert abs(row[0] / (row[3] + row[4] + row[5]) - 1.0) <= 1e-14      # unity DC gain
    for row, f in zip(sos, naive_bank_frequencies(5, 3, 10)):
        a1, a2, b0 = naive_lowpass_coeffs(f, 0.51)
        np.testing.assert_allclose(row, [b0, 0, 0, 1, a1, a2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(bank_frequencies(5, 3, 10), naive_bank_frequencies(5, 3, 10),
                               rtol=1e-15)
    assert bank_frequencies(1, 3, 10)[0] == 0.1
    assert design_bank.n_outputs == 40 and design_bank.n_channels == 8
    assert design_bank.n_filters == 5 and design_bank.kind == "iir"


def test_sos_copy_is_not_a_view(design_bank):
    s = design_bank.sos
    s[:] = 0
    assert design_bank.sos[0, 0] != 0


@pytest.mark.parametrize("args", [(8, 5, 3, 10, 0.51), (3, 1, 4, 4, 0.7), (2, 7, 2, 30, 2.0)])
def test_bank_matches_sosfilt_per_channel_and_filter(args):
    bank = FilterBank(*args)
    m, K = args[0], args[1]
    rng = np.random.default_rng(sum(args[:3]))
    X = rng.normal(size=(1000, m)) * rng.uniform(0.1, 10, size=m)
    Y = np.array([bank.step(x) for x in X])
    assert Y.shape == (1000, m * K)
    for c in range(m):
        for k in range(K):
            ref = sosfilt(bank.sos[k], X[:, c])
            assert np.max(np.abs(Y[:, c * K + k] - ref)) <= 1e-12   # channel-major
    nb = NaiveBank("iir", m, sos=bank.sos)
    assert np.max(np.abs(naive_bank_run(nb, X) - Y)) <= 1e-12
    # run() is the same recursion, and state carries over between run() and step()
    bank.reset()
    Y2 = np.vstack([bank.run(X[:400]), [bank.step(x) for x in X[400:450]], bank.run(X[450:])])
    np.testing.assert_array_equal(Y2, Y)
    np.testing.assert_array_equal(bank.output, Y[-1])


def test_reset_clears_state():
    bank = FilterBank(2, 3, 3, 10)
    y0 = bank.step([1.0, -1.0])
    bank.step([3.0, 2.0])
    bank.reset()
    np.testing.assert_array_equal(bank.output, np.zeros(6))
    np.testing.assert_array_equal(bank.step([1.0, -1.0]), y0)


@pytest.mark.parametrize("T", [3, 5, 8, 10, 30, 100, 400])
def test_impulse_response_lasts_about_1_17_T(T):
    row = lowpass_sos(1.0 / T, 0.51)
    _, h = impulse_duration_above(row, n=4000)
    n_above = int(np.sum(np.abs(h) >= 0.01 * np.max(np.abs(h))))
    if T >= 30:
        assert abs(n_above / T - 1.17) <= 0.01
    else:  # whole samples: within one sample of 1.17 T
        assert abs(n_above - 1.17 * T) <= 1.0
    # and it is a lowpass impulse response: non-negative, sums to the DC gain 1
    assert np.min(h) >= -1e-3 * np.max(h)
    assert abs(np.sum(h) - 1.0) <= 1e-9


def test_delay_line():
    bank = FilterBank.delay_line(3, 4)
    assert bank.kind == "delay" and bank.sos is None and bank.n_outputs == 12
    assert bank.frequencies is None
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 3))
    Y = bank.run(X)
    for t in range(30):
        for k in range(4):
            want = X[t - k] if t >= k else np.zeros(3)
            np.testing.assert_array_equal(Y[t].reshape(3, 4)[:, k], want)
    nb = NaiveBank("delay", 3, n_taps=4)
    np.testing.assert_array_equal(naive_bank_run(nb, X), Y)
    one = FilterBank.delay_line(2, 1)
    np.testing.assert_array_equal(one.step([5.0, 6.0]), [5.0, 6.0])


def test_from_sos():
    rng = np.random.default_rng(5)
    sos = np.array([[0.3, 0.2, 0.1, 2.0, -0.4, 0.1],      # a0 = 2: normalised to 1
                    [1.0, -1.0, 0.0, 1.0, -0.9, 0.0],
                    [0.5, 0.0, 0.5, 1.0, 0.0, 0.81]])
    bank = FilterBank.from_sos(sos, 2)
    want = sos / sos[:, 3:4]
    np.testing.assert_allclose(bank.sos, want, rtol=1e-15)
    X = rng.normal(size=(1000, 2))
    Y = bank.run(X)
    for c in range(2):
        for k in range(3):
            assert np.max(np.abs(Y[:, c * 3 + k] - sosfilt(want[k], X[:, c]))) <= 1e-12
    with pytest.raises(ValueError, match="unstable"):
        FilterBank.from_sos([[1, 0, 0, 1, -2.5, 1.5]], 1)
    with pytest.raises(ValueError, match="a0"):
        FilterBank.from_sos([[1, 0, 0, 0, 0.1, 0]], 1)
    with pytest.raises(ValueError, match="sos"):
        FilterBank.from_sos(np.ones((2, 5)), 1)
    with pytest.raises(ValueError, match="sos"):
        FilterBank.from_sos(np.ones(6), 1)
    with pytest.raises(ValueError, match="sos"):
        FilterBank.from_sos([[1, 0, 0, 1, np.nan, 0]], 1)
    with pytest.raises(TypeError, match="sos"):
        FilterBank.from_sos(np.array([["a"] * 6]), 1)


# --- bad input ---------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,exc,name", [
    (dict(q=0.5), ValueError, "q"),
    (dict(q=0.3), ValueError, "q"),
    (dict(q=-1.0), ValueError, "q"),
    (dict(q=float("nan")), ValueError, "q"),
    (dict(q="0.51"), TypeError, "q"),
    (dict(min_period=1.9), ValueError, "min_period"),
    (dict(min_period=0.0), ValueError, "min_period"),
    (dict(max_period=2.5), ValueError, "max_period"),
    (dict(max_period=float("inf")), ValueError, "max_period"),
    (dict(n_filters=0), ValueError, "n_filters"),
    (dict(n_filters=2.0), TypeError, "n_filters"),
    (dict(n_filters=True), TypeError, "n_filters"),
    (dict(n_channels=0), ValueError, "n_channels"),
    (dict(n_channels="8"), TypeError, "n_channels"),
])
def test_bad_design_arguments(kwargs, exc, name):
    args = dict(n_channels=2, n_filters=3, min_period=3.0, max_period=10.0, q=0.51)
    args.update(kwargs)
    with pytest.raises(exc, match=name):
        FilterBank(**args)


@pytest.mark.parametrize("f,q,name", [(0.6, 0.51, "f"), (0.0, 0.51, "f"), (-0.1, 0.51, "f"),
                                      (0.1, 0.5, "q"), (float("nan"), 0.51, "f")])
def test_lowpass_sos_rejects_impossible_filters(f, q, name):
    with pytest.raises(ValueError, match=name):
        lowpass_sos(f, q)
    assert lowpass_sos(0.5, 0.51).shape == (6,)


def test_delay_line_bad_arguments():
    with pytest.raises(ValueError, match="n_taps"):
        FilterBank.delay_line(2, 0)
    with pytest.raises(TypeError, match="n_taps"):
        FilterBank.delay_line(2, 1.5)
    with pytest.raises(ValueError, match="n_channels"):
        FilterBank.delay_line(0, 3)


BAD_X = [
    (np.ones(3), ValueError), (np.ones((2, 1)), ValueError), (np.ones(0), ValueError),
    (np.array([1.0, np.nan]), ValueError), (np.array([np.inf, 0.0]), ValueError),
    (np.array(["a", "b"]), TypeError), (np.array([1, 2], dtype=object), TypeError),
    (np.array([1 + 1j, 0]), TypeError), (np.array([True, False]), TypeError),
    ("ab", TypeError), (5.0, ValueError),
]


@pytest.mark.parametrize("kind", ["iir", "delay"])
@pytest.mark.parametrize("x,exc", BAD_X, ids=[str(i) for i in range(len(BAD_X))])
def test_bad_step_input_leaves_state_untouched(kind, x, exc):
    bank = FilterBank(2, 3, 3, 10) if kind == "iir" else FilterBank.delay_line(2, 3)
    bank.step([0.3, -0.2])
    bank.step([1.0, 2.0])
    state, layout = bank.kernel_args
    before = snapshot(state, layout)
    with pytest.raises(exc, match=r"\bx\b"):
        bank.step(x)
    with pytest.raises((TypeError, ValueError), match=r"\bX\b"):
        bank.run(x)
    assert_same(before, snapshot(state, layout))


def test_bad_run_input_leaves_state_untouched():
    bank = FilterBank(2, 3, 3, 10)
    bank.step([0.3, -0.2])
    state, layout = bank.kernel_args
    before = snapshot(state, layout)
    X = np.ones((5, 2))
    X[3, 1] = np.nan
    for bad in (X, np.ones((5, 3)), np.ones(5), np.ones((5, 2), dtype=complex)):
        with pytest.raises((TypeError, ValueError), match=r"\bX\b"):
            bank.run(bad)
    assert_same(before, snapshot(state, layout))


def test_accepts_lists_ints_and_float32():
    a, b, c = (FilterBank(2, 3, 3, 10) for _ in range(3))
    ya = a.step([1, 2])
    yb = b.step(np.array([1, 2], dtype=np.int32))
    yc = c.step(np.array([1, 2], dtype=np.float32))
    np.testing.assert_array_equal(ya, yb)
    np.testing.assert_array_equal(ya, yc)
    assert rtcldl.FilterBank(2, 3, 3, 10).step(np.array([1.0, 2.0, 3.0])[::2]).shape == (6,)

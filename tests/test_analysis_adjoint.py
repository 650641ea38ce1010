"""The gradient-following learner ``ClosedLoopLearner(loop_response=h)``.

Against a plain-NumPy twin written from the rule (sum_k h_k E_{s+k} back-propagated
through the stored pass of tick s), against finite differences of the closed loop
on every loop of the analysis sweep, and on the learning goal where T_R = 1 and
the error filter diverge.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import sosfilt

import rtcldl

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


# ------------------------------------------------------------------ twin
class Twin:
    """The rule in plain NumPy: layers W (list), activations, output weights c."""

    def __init__(self, Ws, acts, c, h, eta, lag, mode):
        self.W = [w.copy() for w in Ws]
        self.acts, self.c, self.h, self.eta, self.lag, self.mode = acts, np.asarray(c, float), h, eta, lag, mode
        self.passes, self.errors = [], []

    @staticmethod
    def f(act, s):
        return np.tanh(s) if act == "tanh" else s

    @staticmethod
    def df(act, y):
        return 1.0 - y * y if act == "tanh" else np.ones_like(y)

    def forward(self, u):
        ys, x = [], u
        for W, act in zip(self.W, self.acts):
            x = self.f(act, W @ x)
            ys.append(x)
        self.passes.append((u, ys))
        return float(self.c @ ys[-1])

    def learn(self, s, err):
        u, ys = self.passes[s]
        e = -err * self.c
        deltas = [None] * len(self.W)
        d = e * self.df(self.acts[-1], ys[-1])
        deltas[-1] = d
        for l in range(len(self.W) - 2, -1, -1):
            d = self.df(self.acts[l], ys[l]) * (self.W[l + 1].T @ d)
            deltas[l] = d
        ins = [u] + ys[:-1]
        for l in range(len(self.W)):
            self.W[l] += self.eta * np.outer(deltas[l], ins[l])

    def step(self, u, E):
        t = len(self.errors)
        K = self.h.size
        a = None
        if self.lag == 0:
            a = self.forward(u)
        if self.mode == "incremental":
            for j in range(0 if self.lag == 0 else 1, K):
                if self.h[j] != 0.0 and t - j >= 0:
                    self.learn(t - j, self.h[j] * E)
        else:
            s = t - K + 1
            if s >= 0:
                errs = self.errors[s:] + [E]
                self.learn(s, float(np.dot(self.h, errs)))
        self.errors.append(E)
        if self.lag == 1:
            a = self.forward(u)
        return a


def _setup(lag, mode, seed=0, n_out=2, K=6):
    rng = np.random.default_rng(seed)
    bank = rtcldl.FilterBank(n_channels=2, n_filters=3, min_period=3, max_period=8, q=0.6)
    net = rtcldl.Network(n_inputs=bank.n_outputs, layer_sizes=[4, n_out], activation="tanh", learning_rate=0.05,
                         seed=seed, init="uniform_symmetric", bias=False)
    h = rng.standard_normal(K)
    if lag == 1:
        h[0] = 0.0
    c = np.array([1.0, 3.0])[:n_out]
    learner = rtcldl.ClosedLoopLearner(bank, net, output_weights=c, lag=lag, loop_response=h, adjoint=mode)
    twin = Twin(net.weights, ["tanh", "tanh"], c, h, 0.05, lag, mode)
    P = rng.standard_normal((80, 2))
    E = 0.3 * rng.standard_normal(80)
    # the bank's outputs by scipy, channel-major (DESIGN: u = [p0 f0..fK-1, p1 f0..])
    U = np.column_stack([sosfilt(bank.sos[k:k + 1], P[:, ch]) for ch in range(2) for k in range(3)])
    return learner, twin, P, E, U


@pytest.mark.parametrize("lag", [1, 0])
@pytest.mark.parametrize("mode", ["incremental", "delayed"])
def test_adjoint_learner_matches_the_numpy_twin(lag, mode):
    learner, twin, P, E, U = _setup(lag, mode)
    for t in range(P.shape[0]):
        a = learner.step(P[t], float(E[t]))
        b = twin.step(U[t], float(E[t]))
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12)
    for w, tw in zip(learner.network.weights, twin.W):
        np.testing.assert_allclose(w, tw, rtol=1e-9, atol=1e-12)
    assert learner.ticks == P.shape[0]


def test_run_is_step_bit_for_bit_and_deterministic():
    l1, _, P, E, _ = _setup(1, "incremental", seed=3)
    l2, _, _, _, _ = _setup(1, "incremental", seed=3)
    a = np.array([l1.step(P[t], float(E[t])) for t in range(P.shape[0])])
    b = l2.run(P, E)
    np.testing.assert_array_equal(a, b)
    for w1, w2 in zip(l1.network.weights, l2.network.weights):
        np.testing.assert_array_equal(w1, w2)


def test_save_load_continues_bit_for_bit(tmp_path):
    l1, _, P, E, _ = _setup(1, "delayed", seed=4)
    l1.run(P[:40], E[:40])
    l1.save(tmp_path / "l.npz")
    l2 = rtcldl.ClosedLoopLearner.load(tmp_path / "l.npz")
    np.testing.assert_array_equal(l1.run(P[40:], E[40:]), l2.run(P[40:], E[40:]))


def test_reset_forgets_the_stored_passes_and_learning_false_freezes():
    l1, _, P, E, _ = _setup(1, "delayed", seed=5)
    l1.run(P[:30], E[:30])
    l1.reset()
    w = [x.copy() for x in l1.network.weights]
    # after a reset no pass is old enough for the delayed rule during the first K-1 ticks
    for t in range(5):
        l1.step(P[t], 1.0)
    for a, b in zip(w, l1.network.weights):
        np.testing.assert_array_equal(a, b)
    l1.learning = False
    l1.run(P[:30], E[:30])
    for a, b in zip(w, l1.network.weights):
        np.testing.assert_array_equal(a, b)


def _fresh(**kw):
    bank = rtcldl.FilterBank.delay_line(1, 3)
    net = rtcldl.Network(n_inputs=3, layer_sizes=[1], activation="linear", learning_rate=0.1, seed=0, bias=False)
    return rtcldl.ClosedLoopLearner(bank, net, **kw)


@pytest.mark.parametrize("h, lag, msg", [
    ([0.5, -1.0], 1, "loop_response\\[0\\] must be 0"),
    ([1.0], 1, "K >= 2"),
    ([0.0, 0.0, 0.0], 1, "non-zero"),
    ([0.0, np.nan], 1, "loop_response"),
    ([[0.0, 1.0]], 1, "loop_response"),
])
def test_bad_loop_response_is_refused(h, lag, msg):
    with pytest.raises(ValueError, match=msg):
        _fresh(loop_response=h, lag=lag)


def test_bad_combinations_and_inputs_leave_state_unchanged():
    with pytest.raises(ValueError, match="error_filter or loop_response"):
        _fresh(loop_response=[0.0, -1.0], error_filter=([1.0], [1.0, -0.5]))
    with pytest.raises(ValueError, match="adjoint"):
        _fresh(loop_response=[0.0, -1.0], adjoint="magic")
    lr = _fresh(loop_response=[0.0, -1.0, 0.5])
    for t in range(4):
        lr.step(np.array([0.1 * t]), 0.2)
    before = lr.kernel_args[0].copy(), lr._adjoint.state.copy()
    with pytest.raises(ValueError, match="predictors"):
        lr.step(np.array([np.nan]), 0.1)
    with pytest.raises(ValueError, match="predictors"):
        lr.step(np.array([1.0, 2.0]), 0.1)
    with pytest.raises(ValueError, match="error"):
        lr.step(np.array([1.0]), float("inf"))
    with pytest.raises(ValueError, match="scalar"):
        lr.step(np.array([1.0]), np.array([0.1, 0.2]))
    np.testing.assert_array_equal(before[0], lr.kernel_args[0])
    np.testing.assert_array_equal(before[1], lr._adjoint.state)


def test_divergence_is_reported_and_weights_are_kept():
    lr = _fresh(loop_response=[0.0, -1.0])
    lr.network.learning_rate = 1e300
    lr.step(np.array([1e5]), 0.0)
    w = lr.network.weights[0].copy()
    with pytest.raises(rtcldl.DivergenceError):
        lr.step(np.array([1e5]), 1e10)
    np.testing.assert_array_equal(w, lr.network.weights[0])


# ------------------------------------------------------------------ against finite differences
def test_update_follows_minus_grad_J_on_every_loop_of_the_sweep_both_banks_five_seeds():
    from analysis.checks import SEEDS
    from analysis.gradient import check_descent, cosine_sweep

    rows = []
    for bank in ("resonator", "delay"):
        rows += cosine_sweep(n=120, seeds=SEEDS, rules=("adjoint",), bank=bank)
    assert len(rows) == 2 * 2 * 4 * 9 * 5  # banks x families x delays x gains x seeds
    res = {r.key: r for r in check_descent(rows)}
    for bank in ("resonator", "delay"):
        r = res[f"4-cos-adjoint-{bank}"]
        assert r.kind == "check" and r.passed and r.measured >= 0.99, r.note
    assert min(r["adjoint"] for r in rows) >= 0.99


def test_deep_net_update_follows_minus_grad_J():
    from analysis.adjoint import check_adjoint_deep
    from analysis.gradient import GRAD_LOOPS

    (r,), data = check_adjoint_deep(n=120, seeds=(0, 1), loops=GRAD_LOOPS[1::2])
    assert r.passed and r.measured >= 0.99, r.note
    assert {x["mode"] for x in data["rows"]} == {"incremental", "delayed"}


def test_converges_where_T_R_1_and_the_error_filter_diverge():
    from analysis.learning import check_learning_goal

    res, fig = check_learning_goal(n=6000)
    r = {x.key: x for x in res}
    assert r["5-paper-d2"].kind == "claim" and r["5-paper-d2"].passed is False
    assert r["5-filter-d2"].passed is False
    g = r["5-adjoint"]
    assert g.kind == "check" and g.passed and g.measured <= 0.01, g.note
    assert "z^-2/(1-z^-1)" in g.note and "never" not in g.note.split("z^-2/(1-z^-1)")[1][:40]


def test_vectorised_fixed_action_loop_equals_the_tick_by_tick_loop():
    from analysis.gradient import stability_limit
    from analysis.linear_loop import LoopSpec, disturbance, fixed_action_error, run_loop

    d = disturbance(300, 3)
    a = 0.3 * disturbance(300, 4)
    for fam in ("delay", "integrator"):
        for dl in (1, 3):
            spec = LoopSpec(fam, dl, 0.6 * stability_limit(fam, dl))
            np.testing.assert_allclose(fixed_action_error(spec, d, a), run_loop(spec, d, a_p=a).e,
                                       rtol=1e-10, atol=1e-12)


def test_adjoint_kernel_is_callable_from_user_njit_code():
    from numba import njit

    from rtcldl.kernels.adjoint import adjoint_tick

    @njit
    def my_loop(ls, ll, ast, al, P, E, out):
        for t in range(P.shape[0]):
            out[t] = adjoint_tick(ls, ll, ast, al, P[t], E[t])

    l1, _, P, E, _ = _setup(1, "incremental", seed=7)
    l2, _, _, _, _ = _setup(1, "incremental", seed=7)
    out = np.empty(P.shape[0])
    my_loop(l1.kernel_args[0], l1.kernel_args[1], l1._adjoint.state, l1._adjoint.layout, P, E, out)
    np.testing.assert_array_equal(out, l2.run(P, E))
    for w1, w2 in zip(l1.network.weights, l2.network.weights):
        np.testing.assert_array_equal(w1, w2)

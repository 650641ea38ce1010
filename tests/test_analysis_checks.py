"""Checks 1-5 and 8 of the z-space verification, with their tolerances asserted.

Quick settings (shorter runs, smaller sweeps) keep the whole file well under
30 s; the tolerances are the ones of the issue, not loosened.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("control")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's analysis/ package

from scipy.signal import lfilter  # noqa: E402

from analysis import checks, gradient, learning  # noqa: E402
from analysis.linear_loop import (  # noqa: E402
    LoopSpec,
    deadbeat_action,
    desired_action,
    disturbance,
    make_learner,
    run_loop,
)

QUICK_LOOPS = (LoopSpec("delay", 1, 0.0), LoopSpec("delay", 2, 0.99), LoopSpec("integrator", 1, 0.0),
               LoopSpec("integrator", 1, 1.98), LoopSpec("integrator", 2, 0.97))


def by_key(results):
    return {r.key: r for r in results}


# ------------------------------------------------------------ the test loop itself
def test_linear_loop_matches_hand_derived_lfilter():
    # Q = z^-2, H = 0.5: E = -z^-2 / (1 + 0.5 z^-2) (D z^-T + A_P)
    spec = LoopSpec("delay", 2, 0.5, T=3)
    d = disturbance(300, seed=3)
    a_p = np.random.default_rng(4).normal(size=300)
    run = run_loop(spec, d, a_p=a_p)
    x_ext = np.r_[np.zeros(3), d[:-3]] + a_p
    np.testing.assert_allclose(run.e, lfilter([0, 0, -1.0], [1, 0, 0.5], x_ext), atol=1e-12)
    np.testing.assert_allclose(run.a_r, 0.5 * run.e)


def test_controller_sees_predictor_at_once_and_error_of_this_tick():
    seen = []
    spec = LoopSpec("integrator", 1, 0.5, T=2)
    d = disturbance(50, seed=1)

    def controller(p, e):
        seen.append((p[0], e))
        return 0.0

    run = run_loop(spec, d, controller=controller)
    np.testing.assert_array_equal([s[0] for s in seen], d)
    np.testing.assert_array_equal([s[1] for s in seen], run.e)


def test_deadbeat_action_is_solved_from_the_recursion():
    spec = LoopSpec("integrator", 2, 0.5, T=3)
    d = disturbance(200, seed=2)
    ap = deadbeat_action(spec, d)
    assert np.max(np.abs(run_loop(spec, d, a_p=ap).e)) < 1e-12
    np.testing.assert_allclose(ap, desired_action(spec, d), atol=1e-12)
    assert np.max(np.abs(run_loop(spec, d).e)) > 0.5  # without it, E is not zero


# ------------------------------------------------------------------ checks 1-3
def test_check1_eq1_holds_to_1e9():
    (r,), fig = checks.check_eq1(loops=QUICK_LOOPS, n=400)
    assert r.tolerance == 1e-9 and r.key == "1"
    assert r.passed and r.measured <= 1e-9
    assert len(fig["rows"]) == len(QUICK_LOOPS)


def test_check1_is_deterministic():
    a = checks.check_eq1(loops=QUICK_LOOPS[:2], n=200)[1]["rows"]
    b = checks.check_eq1(loops=QUICK_LOOPS[:2], n=200)[1]["rows"]
    assert a == b


def test_check2_T_R_impulse_linear_holds_to_1e9():
    (r,), fig = checks.check_T_R_linear(loops=QUICK_LOOPS, n=300)
    assert r.tolerance == 1e-9 and r.key == "2-linear"
    assert r.passed and r.measured <= 1e-9
    # the impulse really changed E (the comparison is not 0 == 0)
    assert np.max(np.abs(fig["dE"])) >= 1.0 - 1e-12
    assert fig["label"] == QUICK_LOOPS[-1].label


def test_check2_compares_a_nonzero_response():
    # T_R's impulse response is non-trivial for every loop of the sweep
    for spec in QUICK_LOOPS:
        assert np.max(np.abs(spec.zspace().impulse_response(50).y)) >= 1.0 - 1e-12


def test_check3_eq10_printed_only_without_reflex_corrected_always():
    res, _ = checks.check_eq10(loops=QUICK_LOOPS, n=400)
    r = by_key(res)
    assert r["3-printed-H0"].passed and r["3-printed-H0"].measured <= 1e-9
    # with a reflex the printed E = Q_R E_o is off by O(1) (the pure delay: exactly H_R)
    assert r["3-printed"].passed is False and r["3-printed"].measured > 0.5
    assert r["3-corrected"].passed and r["3-corrected"].measured <= 1e-9
    assert r["3-iff"].passed and r["3-iff"].measured <= 1e-9


# -------------------------------------------------------------------- check 4
def test_check4_gradient_matches_finite_differences():
    loops = (LoopSpec("delay", 2, 0.9), LoopSpec("integrator", 1, 0.5))
    res, _ = gradient.check_gradient(n=250, loops=loops)
    r = by_key(res)
    assert r["4-linear"].tolerance == 1e-4 and r["4-linear"].passed and r["4-linear"].measured <= 1e-4
    assert r["4-tanh"].passed and r["4-tanh"].measured <= 1e-4


def test_gradient_with_T_R_1_is_not_the_gradient():
    # Replacing T_R by 1 in the prediction must disagree with finite differences.
    spec = LoopSpec("integrator", 1, 0.5)
    d = disturbance(250, seed=4)
    w = [np.array([[0.3, -0.2, 0.1, 0.4, -0.1]])]
    _, e = gradient.cost(spec, d, "linear", w)
    g = gradient.gradient_signal(d, "linear", w)
    fd = gradient.fd_gradient(spec, d, "linear", w, 1e-3)
    exact = gradient.zspace_gradient(spec, e, g)
    naive = 2.0 * e @ g
    assert np.linalg.norm(fd - exact) / np.linalg.norm(fd) < 1e-8
    assert np.linalg.norm(fd - naive) / np.linalg.norm(fd) > 0.5


def test_descent_sweep_exact_case_and_instability():
    rows = gradient.cosine_sweep(n=400, delays=(1, 3), fractions=(0.0, 0.97))
    first = next(r for r in rows if r["family"] == "delay" and r["delay"] == 1 and r["fraction"] == 0.0)
    # Q_R = z^-1, H_R = 0: -T_R = z^-1, so lag=1 with e = E is exact gradient descent.
    assert first["T_R=1"] == pytest.approx(1.0, abs=1e-6)
    assert first["T_R filter"] == pytest.approx(1.0, abs=1e-6)
    near = next(r for r in rows if r["family"] == "delay" and r["delay"] == 3 and r["fraction"] == 0.97)
    assert near["T_R=1"] < 0.0  # close to instability the simplification points uphill
    res = gradient.check_descent(rows)
    assert {r.key for r in res} == {"4-cos-paper-resonator", "4-cos-filter-resonator"}
    assert by_key(res)["4-cos-paper-resonator"].measured == pytest.approx(min(r["T_R=1"] for r in rows))


# -------------------------------------------------------------------- check 5
def test_check5_learning_goal_both_rules():
    res, fig = learning.check_learning_goal(n=6000, mismatch=())  # the full run: the filter needs ~4200 ticks
    r = by_key(res)
    for key in ("5-paper", "5-filter"):
        assert r[key].tolerance == 0.01
        assert r[key].passed and r[key].measured <= 0.01, r[key].note
    curve = fig["curves"][("T_R=1", "Q_R=z^-1, H_R=0.5, T=3")]
    assert curve[:100].max() > 0.5 and curve[-100:].max() < 0.01  # it started large and went to 0


def test_convergence_step():
    e = np.r_[np.ones(300), np.zeros(300)]
    # tick 399 is the first whose 100-tick window (300..399) holds only zeros
    assert learning.convergence_step(e, 1.0, frac=0.01, w=100) == 399
    assert learning.convergence_step(np.ones(500), 1.0) is None


# -------------------------------------------------------------------- check 8
def test_check8_update_is_the_eq14_correlation():
    (r,), _ = gradient.check_eq14(n=300)
    assert r.key == "8" and r.passed and r.measured <= 1e-9
    assert "literal" in r.note


def test_learning_rate_zero_leaves_weights_unchanged_in_loop():
    # The gradient signal relies on learn() with eta = 0 computing deltas but not updating.
    learner = make_learner(layer_sizes=(4, 1), activation="tanh", learning_rate=0.0, seed=1, init="uniform")
    w0 = [w.copy() for w in learner.network.weights]
    run_loop(LoopSpec("delay", 1, 0.5), disturbance(100), controller=learner.step)
    for a, b in zip(w0, learner.network.weights):
        np.testing.assert_array_equal(a, b)

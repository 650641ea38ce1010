"""The fused learner kernels (``learner_tick``, ``learner_tick_vec``, ``learner_run``) vs the
NumPy twin ``NaiveLearner``; status codes; calls from a user's njit; no allocation per tick.

Tolerance: 1e-12 absolute on every action and weight over 500 random ticks (fastmath
may reassociate the dot products; observed differences are ~1e-14 for O(1) actions).
"""
from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from naive import assert_same, max_abs, naive_learner_from, snapshot
from numba import njit

import rtcldl
from rtcldl import kernels as K
from rtcldl.kernels import layout as L

JIT = not numba.config.DISABLE_JIT
TICKS = 500
TOL = 1e-12
EF_BA = ([0.5, 0.3], [1.0, -0.4])
EF_SOS = np.array([[0.2, 0.1, 0.0, 1.0, -0.5, 0.1], [1.0, -0.3, 0.2, 1.0, 0.2, 0.3]])
EF_DELAY = ([0.0, 1.0], [1.0])     # a pure one-tick delay


def make_learner(m=3, K_=4, sizes=(6, 4, 2), act="tanh", bias=False, prop="backprop",
                 ef=None, lag=1, kind="iir", gains=None, seed=0, eta=0.02, c=None):
    if kind == "iir":
        bank = rtcldl.FilterBank(m, K_, 3, 10)
    else:
        bank = rtcldl.FilterBank.delay_line(m, K_)
    net = rtcldl.Network(bank.n_outputs, list(sizes), activation=act, learning_rate=eta,
                         seed=seed, init="uniform_symmetric", init_scale=1.0, bias=bias,
                         bias_learning_rate=0.01, input_gains=gains, propagation=prop)
    if bias:
        rng = np.random.default_rng(seed + 7)
        net.set_biases([rng.normal(size=n) * 0.3 for n in sizes])
    if c is None:
        c = np.random.default_rng(seed + 1).normal(size=sizes[-1])
    return rtcldl.ClosedLoopLearner(bank, net, output_weights=c, error_filter=ef, lag=lag)


CASES = [
    # kwargs for make_learner, vector error
    (dict(), False),
    (dict(lag=0), False),
    (dict(ef=EF_BA), True),
    (dict(ef=EF_BA, lag=0), False),
    (dict(ef=EF_SOS, lag=0, prop="local"), True),
    (dict(ef=EF_DELAY, kind="delay", act="sigmoid_centered"), True),
    (dict(kind="delay", K_=3, act="relu", bias=True, lag=0), True),
    (dict(sizes=(5, 1), act="linear", gains=[0.5, 1.0], eta=0.002, ef=EF_SOS), False),
    (dict(sizes=(3,), act="sigmoid_centered", prop="local", bias=True, lag=0), True),
    (dict(m=8, K_=5, sizes=(12, 6, 1), act="tanh", gains=[0.01, 1, 1]), False),
    (dict(m=6, K_=5, sizes=(11, 11, 11, 3), bias=True, prop="local", ef=EF_BA, lag=1), True),
]


def _ids(c):
    kw, vec = c
    return "-".join(f"{k}={'y' if k == 'ef' else v}" for k, v in kw.items()) + f"-vec{int(vec)}"


@pytest.mark.parametrize("case", CASES, ids=[_ids(c) for c in CASES])
def test_learner_tick_500_ticks_vs_naive(case):
    kw, vec = case
    lrn = make_learner(**kw)
    nv = naive_learner_from(lrn)
    state, layout = lrn.kernel_args
    n_out = lrn.network.n_outputs
    m = lrn.filterbank.n_channels
    rng = np.random.default_rng(123)
    worst_a = worst_w = 0.0
    for t in range(TICKS):
        p = rng.normal(size=m)
        if t == TICKS // 2:       # freeze for a stretch: the forward pass and filters still run
            state[layout[L.LRN_OFF_SCALARS] + L.LS_LEARNING] = 0.0
            nv.learning = False
        if t == TICKS // 2 + 20:
            state[layout[L.LRN_OFF_SCALARS] + L.LS_LEARNING] = 1.0
            nv.learning = True
        if vec:
            e = rng.normal(size=n_out) * 0.3
            a = K.learner_tick_vec(state, layout, p, e)
        else:
            e = float(rng.normal()) * 0.3
            a = K.learner_tick(state, layout, p, e)
        an = nv.tick(p, e)
        worst_a = max(worst_a, abs(a - an))
        assert math.isfinite(a)
        if t % 50 == 0 or t == TICKS - 1:
            for W, Wn in zip(lrn.network.weights, nv.net.W):
                worst_w = max(worst_w, max_abs(W, Wn))
            if nv.sos is not None:
                ez = state[layout[L.LRN_OFF_EFSTATE]:layout[L.LRN_OFF_SCALARS]]
                worst_w = max(worst_w, max_abs(ez, nv.ez.ravel()))
            assert max_abs(lrn.filterbank.output, nv.bank.out) <= TOL
        assert worst_a <= TOL and worst_w <= TOL, (t, worst_a, worst_w)
    assert lrn.ticks == TICKS
    assert lrn.network.updates == nv.net.updates
    assert max(np.max(np.abs(w - w0)) for w, w0 in
               zip(lrn.network.weights, lrn.network.initial_weights)) > 1e-4


@pytest.mark.parametrize("lag", [0, 1])
@pytest.mark.parametrize("vec", [False, True])
def test_learner_run_equals_repeated_ticks_bit_for_bit(lag, vec):
    T = 300 if JIT else 80
    a = make_learner(lag=lag, ef=EF_BA, seed=4)
    b = make_learner(lag=lag, ef=EF_BA, seed=4)
    rng = np.random.default_rng(8)
    P = rng.normal(size=(T, 3))
    E = rng.normal(size=(T, 2 if vec else 1)) * 0.4
    out = np.full(T, np.nan)
    assert K.learner_run(*a.kernel_args, P, E, out) == T
    sb, lb = b.kernel_args
    out2 = np.array([K.learner_tick_vec(sb, lb, P[t], E[t]) if vec else
                     K.learner_tick(sb, lb, P[t], float(E[t, 0])) for t in range(T)])
    assert out.tobytes() == out2.tobytes()
    # the whole state, except learner_tick's one-slot scratch copy of the scalar error
    keep = np.ones(sb.size, bool)
    keep[lb[L.LRN_OFF_SCALARS] + L.LS_ERROR_SLOT] = False
    assert a.kernel_args[0][keep].tobytes() == sb[keep].tobytes()
    nv = naive_learner_from(make_learner(lag=lag, ef=EF_BA, seed=4))
    assert max_abs(nv.run(P, E), out) <= TOL


def test_lag_timing_on_the_first_ticks():
    """lag=1: the first tick only runs the forward pass; lag=0 learns on the first tick."""
    for lag, updates_after_1 in ((1, 0), (0, 1)):
        lrn = make_learner(lag=lag)
        s, lay = lrn.kernel_args
        K.learner_tick(s, lay, np.ones(3), 0.5)
        assert lrn.network.updates == updates_after_1
        K.learner_tick(s, lay, np.ones(3), 0.5)
        assert lrn.network.updates == updates_after_1 + 1
    # lag=1 learns E_t against the activations of tick t-1
    lrn = make_learner(lag=1, sizes=(3, 1))
    s, lay = lrn.kernel_args
    K.learner_tick(s, lay, np.array([1.0, 2.0, 3.0]), 0.0)
    y_prev = lrn.network.layer_outputs
    u_prev = lrn.filterbank.output
    W0 = lrn.network.weights
    K.learner_tick(s, lay, np.array([-5.0, 0.0, 5.0]), 0.25)
    d_out = 0.25 * (1 - y_prev[1] ** 2)
    np.testing.assert_allclose(lrn.network.weights[1] - W0[1], 0.02 * np.outer(d_out, y_prev[0]),
                               rtol=1e-12, atol=1e-16)
    d_hid = (1 - y_prev[0] ** 2) * (W0[1].T @ d_out)
    np.testing.assert_allclose(lrn.network.weights[0] - W0[0], 0.02 * np.outer(d_hid, u_prev),
                               rtol=1e-12, atol=1e-16)


# --- status codes ------------------------------------------------------------------------------
def test_refused_ticks_write_nothing():
    lrn = make_learner(ef=EF_BA, lag=1)
    s, lay = lrn.kernel_args
    for t in range(3):
        K.learner_tick(s, lay, np.ones(3) * t, 0.1)
    before = snapshot(s)
    bad = [
        (lambda: K.learner_tick(s, lay, np.ones(3), math.nan), (np.ones(3), [math.nan]),
         L.ERR_E_NONFINITE),
        (lambda: K.learner_tick(s, lay, np.ones(3), math.inf), (np.ones(3), [math.inf]),
         L.ERR_E_NONFINITE),
        (lambda: K.learner_tick(s, lay, np.ones(4), 0.1), (np.ones(4), [0.1]), L.ERR_X_SHAPE),
        (lambda: K.learner_tick(s, lay, np.array([1.0, np.nan, 0]), 0.1),
         (np.array([1.0, np.nan, 0]), [0.1]), L.ERR_X_NONFINITE),
        (lambda: K.learner_tick_vec(s, lay, np.ones(3), np.ones(3)), (np.ones(3), np.ones(3)),
         L.ERR_E_SHAPE),
        (lambda: K.learner_tick_vec(s, lay, np.ones(3), np.array([0.0, -np.inf])),
         (np.ones(3), [0.0, -np.inf]), L.ERR_E_NONFINITE),
        (lambda: K.learner_tick_vec(s, lay, np.ones(2), np.ones(2)), (np.ones(2), np.ones(2)),
         L.ERR_X_SHAPE),
    ]
    for call, (x, e), code in bad:
        assert math.isnan(call())
        assert K.learner_check(s, lay, x, np.asarray(e, float)) == code
        assert_same(before, snapshot(s))
        assert K.learner_status(s, lay) == L.OK
    P = np.ones((4, 3))
    P[2, 1] = np.inf
    out = np.zeros(4)
    assert K.learner_run(s, lay, P, np.zeros((4, 1)), out) == 2
    assert lrn.ticks == 5


def test_divergence_status_and_error_filter_not_committed():
    lrn = make_learner(ef=EF_BA, lag=1, act="linear", sizes=(2, 1), eta=0.5)
    s, lay = lrn.kernel_args
    K.learner_tick(s, lay, np.ones(3), 0.1)
    K.learner_tick(s, lay, np.ones(3), 0.1)
    ef_before = s[lay[L.LRN_OFF_EFSTATE]:lay[L.LRN_OFF_SCALARS]].copy()
    W_before = snapshot(*lrn.network.weights)
    bank_before = snapshot(lrn.filterbank.kernel_args[0])
    a = K.learner_tick(s, lay, np.ones(3), 1e306)
    assert math.isnan(a)
    assert K.learner_check(s, lay, np.ones(3), np.array([1e306])) == L.OK  # input was fine
    assert K.learner_status(s, lay) == L.ERR_DIVERGED + 0
    assert_same(W_before, snapshot(*lrn.network.weights))
    np.testing.assert_array_equal(s[lay[L.LRN_OFF_EFSTATE]:lay[L.LRN_OFF_SCALARS]], ef_before)
    assert_same(bank_before, snapshot(lrn.filterbank.kernel_args[0]))  # lag 1: learn came first
    assert lrn.ticks == 2
    K.learner_clear_status(s, lay)
    assert K.learner_status(s, lay) == L.OK
    # the learner goes on normally afterwards
    assert math.isfinite(K.learner_tick(s, lay, np.ones(3), 0.1))


# --- from the user's own njit code ---------------------------------------------------------
# One user function covers all three entry points (each njit caller costs seconds to compile).
@njit
def _user_ticks(state, layout, P, E, out, mode, n_rep):
    """mode 0: learner_tick with E[t, 0]; 1: learner_tick_vec with E[t]; 2: learner_run.
    The loop over the rows of P is repeated n_rep times; writes out, allocates nothing."""
    done = 0
    for _ in range(n_rep):
        if mode == 2:
            done += K.learner_run(state, layout, P, E, out)
        else:
            for t in range(P.shape[0]):
                if mode == 0:
                    out[t] = K.learner_tick(state, layout, P[t], E[t, 0])
                else:
                    out[t] = K.learner_tick_vec(state, layout, P[t], E[t])
                done += 1
    bs, bl, ns, nl = K.learner_parts(state, layout)
    return done, K.learner_status(state, layout), ns.shape[0], K.bank_output(bs, bl).shape[0]


@njit
def _user_bank(state, layout, X):
    """bank_step row by row over the first half, bank_run over the rest."""
    Y = np.empty((X.shape[0], K.bank_output(state, layout).shape[0]))
    h = X.shape[0] // 2
    for t in range(h):
        K.bank_step(state, layout, X[t])
        Y[t] = K.bank_output(state, layout)
    done = K.bank_run(state, layout, X[h:], Y[h:])
    return Y, h + done


def test_learner_kernels_from_user_njit():
    T = 100
    rng = np.random.default_rng(2)
    P = rng.normal(size=(T, 3))
    E = rng.normal(size=(T, 1)) * 0.3
    E2 = rng.normal(size=(T, 2)) * 0.3
    outs = {}
    for mode, EE in ((0, E), (1, E2), (2, E), (2, E2)):
        lrn = make_learner(ef=EF_BA, seed=3)
        out = np.full(T, np.nan)
        done, st, ns_len, nb = _user_ticks(*lrn.kernel_args, P, EE, out, mode, 1)
        assert done == T and st == 0 and nb == 12
        assert ns_len == lrn.network.kernel_args[0].shape[0]
        nv = naive_learner_from(make_learner(ef=EF_BA, seed=3))
        assert max_abs(out, nv.run(P, EE)) <= TOL
        outs[mode, EE.shape[1]] = out
    assert outs[0, 1].tobytes() == outs[2, 1].tobytes()
    assert outs[1, 2].tobytes() == outs[2, 2].tobytes()
    bank = rtcldl.FilterBank(3, 4, 3, 10)
    Y, done = _user_bank(*bank.kernel_args, P)
    assert done == T
    from scipy.signal import sosfilt
    for k in range(4):
        np.testing.assert_allclose(Y[:, k::4], sosfilt(bank.sos[k], P, axis=0), rtol=0,
                                   atol=1e-12)


# --- no allocation per tick -------------------------------------------------------------------
@pytest.mark.skipif(not JIT, reason="allocation statistics need compiled code")
def test_no_allocation_per_tick():
    from numba.core.runtime import _nrt_python, rtsys

    was_enabled = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()   # what NUMBA_NRT_STATS=1 does
    try:
        _check_no_allocation(rtsys)
    finally:
        if not was_enabled:
            _nrt_python.memsys_disable_stats()


def _check_no_allocation(rtsys):
    def allocs(*args):
        _user_ticks(*args)              # compile and warm up
        before = rtsys.get_allocation_stats()
        _user_ticks(*args)
        after = rtsys.get_allocation_stats()
        return after.alloc - before.alloc, after.mi_alloc - before.mi_alloc

    for kw in (dict(ef=EF_BA, lag=1), dict(ef=EF_SOS, lag=0, bias=True),
               dict(m=8, K_=5, sizes=(11, 11, 11, 3), kind="delay")):
        lrn = make_learner(**kw)
        s, lay = lrn.kernel_args
        x = np.linspace(-1, 1, lrn.filterbank.n_channels)
        P = np.tile(x, (50, 1))
        E1 = np.full((50, 1), 0.01)
        Ev = np.full((50, lrn.network.n_outputs), 0.01)
        out = np.empty(50)
        # 50 ticks and 50 * 40 ticks per call allocate the same (the argument boxing only).
        # The counters are process-wide, so a stray allocation elsewhere (seen once in a
        # full run) can land inside one window: take the best of three.  A per-tick
        # allocation would add >= 1950 to every window.
        for mode, E in ((0, E1), (1, Ev), (2, E1), (2, Ev)):
            extra = [tuple(a - b for a, b in zip(allocs(s, lay, P, E, out, mode, 40),
                                                 allocs(s, lay, P, E, out, mode, 1)))
                     for _ in range(3)]
            assert min(extra) == (0, 0), extra
        assert lrn.ticks > 4 * 41 * 2 * 50 * 3 - 1 and math.isfinite(out[-1])


@pytest.mark.parametrize("vec", [False, True])
def test_step_through_the_packed_buffer_equals_learner_tick_on_kernel_args(vec):
    """``ClosedLoopLearner.step`` calls ``learner_step`` on one packed buffer; ``kernel_args``
    are views into it, so both entry points see and leave the same state, bit for bit."""
    import llvmlite.binding

    # Two compiled entry points of one arithmetic: LLVM 22 orders their sums alike; LLVM 14
    # (numba 0.60) may regroup a product across the inlining boundary (measured: 1 ulp), so
    # there the two agree to rounding (tests/test_golden.py has the same exception).
    exact = numba.config.DISABLE_JIT or llvmlite.binding.llvm_version_info[0] >= 22
    a, b = (make_learner(m=4, sizes=(6, 3), ef=EF_BA, bias=True) for _ in range(2))
    rng = np.random.default_rng(4)
    sb, lb = b.kernel_args
    for t in range(200):
        p = rng.normal(size=4)
        e = rng.normal(size=3) * 0.1 if vec else float(rng.normal() * 0.1)
        got = a.step(p, e)
        want = K.learner_tick_vec(sb, lb, p, e) if vec else K.learner_tick(sb, lb, p, e)
        assert got == want if exact else abs(got - want) <= 1e-13 * max(1.0, abs(want))
    if exact:
        assert a.kernel_args[0].tobytes() == sb.tobytes()
    else:
        np.testing.assert_allclose(a.kernel_args[0], sb, rtol=1e-12, atol=1e-15)
    assert a.kernel_args[1].tobytes() == lb.tobytes() and a.ticks == 200
    # the views and the buffer are one memory: a tick through kernel_args shows in step's state
    sa, la = a.kernel_args
    K.learner_tick(sa, la, np.zeros(4), 0.0)
    assert a.ticks == 201

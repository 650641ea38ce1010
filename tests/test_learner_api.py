"""ClosedLoopLearner: step/run against the kernels and the NumPy twin, lag, output weights,
error filter, learning flag, reset, bad input (all state snapshotted), divergence, determinism."""
from __future__ import annotations

import math

import numpy as np
import pytest
from naive import assert_same, max_abs, naive_learner_from, snapshot
from scipy.signal import lfilter, sosfilt

import rtcldl
from rtcldl import ClosedLoopLearner, DivergenceError, FilterBank, Network, error_filter_sos, kernels as K

EF = ([0.5, 0.3], [1.0, -0.4])


def make(lag=1, ef=None, sizes=(5, 3), c=None, seed=0, m=3, nf=4, act="tanh", eta=0.05,
         bank=None):
    bank = FilterBank(m, nf, 3, 10) if bank is None else bank
    net = Network(bank.n_outputs, list(sizes), activation=act, learning_rate=eta, seed=seed,
                  init="uniform_symmetric")
    return ClosedLoopLearner(bank, net, output_weights=c, error_filter=ef, lag=lag)


def all_state(lrn):
    s, lay = lrn.kernel_args
    bs, bl = lrn.filterbank.kernel_args
    ns, nl = lrn.network.kernel_args
    return snapshot(s, lay, bs, bl, ns, nl, *lrn.network.initial_weights, lrn.output_weights,
                    *([] if lrn.error_filter is None else [lrn.error_filter]),
                    np.array([lrn.ticks, lrn.learning, lrn.network.updates], float))


def test_issue_example_runs():
    bank = rtcldl.FilterBank(n_channels=8, n_filters=5, min_period=3, max_period=10, q=0.51)
    net = rtcldl.Network(n_inputs=bank.n_outputs, layer_sizes=[12, 6, 1], activation="tanh",
                         learning_rate=1e-2, seed=0)
    learner = rtcldl.ClosedLoopLearner(bank, net)
    rng = np.random.default_rng(0)
    predictors, error = rng.normal(size=(200, 8)), rng.normal(size=200) * 0.1
    for t in range(200):
        a_p = learner.step(predictors[t], error[t])
        assert type(a_p) is float and math.isfinite(a_p)
    assert learner.ticks == 200 and net.updates == 199
    assert net.weight_distance()[0] > 0   # the network's view shows what the learner learnt


@pytest.mark.parametrize("lag", [0, 1])
@pytest.mark.parametrize("ef", [None, EF])
@pytest.mark.parametrize("vec", [False, True])
def test_step_matches_twin_and_run_matches_step(lag, ef, vec):
    T = 300
    c = np.array([1.0, 3.0, 5.0])
    a, b = make(lag, ef, c=c, seed=2), make(lag, ef, c=c, seed=2)
    nv = naive_learner_from(make(lag, ef, c=c, seed=2))
    rng = np.random.default_rng(5)
    P = rng.normal(size=(T, 3))
    E = rng.normal(size=(T, 3)) * 0.2 if vec else rng.normal(size=T) * 0.2
    out_step = np.array([a.step(P[t], E[t]) for t in range(T)])
    out_run = np.concatenate([b.run(P[:100], E[:100]), b.run(P[100:], E[100:])])
    assert out_step.tobytes() == out_run.tobytes()           # run == repeated step, bit for bit
    for wa, wb in zip(a.network.weights, b.network.weights):
        assert wa.tobytes() == wb.tobytes()
    assert max_abs(out_step, nv.run(P, E)) <= 1e-12
    assert a.ticks == b.ticks == T


def test_step_accepts_numbers_lists_and_arrays():
    outs = []
    for err in (0.25, np.float64(0.25), np.float32(0.25), np.array(0.25), np.array([0.25]),
                np.full(3, 0.25)):
        lrn = make(seed=1)
        outs.append([lrn.step([1, 2, 3], err), lrn.step(np.array([0.5, 0.0, -1.0]), err)])
    for o in outs[1:]:
        assert o == outs[0]
    lrn = make(seed=1)
    a = lrn.step(np.array([1, 2, 3], dtype=np.int32), 0)
    assert a == make(seed=1).step(np.array([1.0, 2.0, 3.0]), 0.0)
    big = np.arange(6.0)
    assert make(seed=1).step(big[::2], 0.1) == make(seed=1).step(np.array([0.0, 2, 4]), 0.1)
    # a column of a C array, a row of a Fortran array and a read-only array give the
    # same action as a fresh contiguous vector
    ref = make(seed=1).step(np.array([1.0, 2.0, 3.0]), 0.1)
    frozen = np.array([1.0, 2.0, 3.0])
    frozen.setflags(write=False)
    for p in (np.array([[1.0, 0], [2, 0], [3, 0]])[:, 0],
              np.asfortranarray(np.array([[1.0, 2, 3], [0, 0, 0]]))[0], frozen):
        assert make(seed=1).step(p, 0.1) == ref


def test_inputs_that_the_unchecked_entry_point_would_misread_take_the_checked_path():
    """``step`` hands a float64 vector straight to the compiled entry point, which checks
    neither dtype nor dimensions: an int64 vector (same element size), a big-endian one, a
    subclass and a 2-D array must all be converted or refused, never read as raw bytes."""
    ref = make(seed=1).step(np.array([1.0, 2.0, 3.0]), 0.1)
    for p in (np.array([1, 2, 3], dtype=np.int64), np.array([1.0, 2.0, 3.0], dtype=">f8"),
              np.array([1.0, 2.0, 3.0]).view(type("Sub", (np.ndarray,), {})),
              np.array([3.0, 2.0, 1.0])[::-1]):
        assert make(seed=1).step(p, 0.1) == ref, p.dtype
    for p in (np.ones((1, 3)), np.ones((3, 3)), np.float64(1.0)):
        with pytest.raises(ValueError, match="predictors"):
            make(seed=1).step(p, 0.1)
    assert make(seed=1).step(np.array([1.0, 2.0, 3.0]), np.float64(0.1)) == ref


def test_output_weights_and_action():
    c = np.array([1.0, 3.0, 5.0])
    lrn = make(c=c, lag=1)
    a = lrn.step(np.array([0.3, -0.1, 0.2]), 0.0)
    y = lrn.network.layer_outputs[-1]
    assert abs(a - c @ y) <= 1e-15
    np.testing.assert_array_equal(lrn.output_weights, c)
    np.testing.assert_array_equal(make().output_weights, np.ones(3))


def test_learning_flag_freezes_weights():
    lrn = make(ef=EF)
    lrn.step(np.ones(3), 0.1)
    lrn.learning = False
    assert lrn.learning is False
    W = snapshot(*lrn.network.weights)
    outs = [lrn.step(np.ones(3) * t, 0.5) for t in range(10)]
    assert_same(W, snapshot(*lrn.network.weights))
    assert len(set(outs)) > 1             # the forward pass still runs
    lrn.learning = True
    lrn.step(np.ones(3), 0.5)
    assert not np.array_equal(W[0], lrn.network.weights[0])
    with pytest.raises(TypeError, match="learning"):
        lrn.learning = 1


def test_reset_keeps_weights_and_replays():
    lrn = make(ef=EF, lag=1)
    rng = np.random.default_rng(1)
    P, E = rng.normal(size=(20, 3)), rng.normal(size=20)
    lrn.run(P, E)
    W = lrn.network.weights
    lrn.reset()
    assert lrn.ticks == 0
    for wa, wb in zip(W, lrn.network.weights):
        np.testing.assert_array_equal(wa, wb)
    np.testing.assert_array_equal(lrn.filterbank.output, 0)
    # after reset the learner behaves like a fresh one holding these weights
    fresh = make(ef=EF, lag=1)
    fresh.network.set_weights(W)
    np.testing.assert_array_equal(lrn.run(P, E), fresh.run(P, E))


# --- error filter ---------------------------------------------------------------------------
@pytest.mark.parametrize("filt", [
    ([0.5, 0.3], [1.0, -0.4]),
    ([2.0], [4.0]),                               # a gain
    ([0.0, 0.0, 1.0], [1.0]),                     # z^-2
    ([0.0, 0.3, -0.2], [1.0, -0.5]),              # one-tick delay plus a pole
    ([0.0, 0.0, 0.0, 1.0, 0.5], [2.0, -1.0, 0.3]),
    ([1.0, 0.2, 0.1, 0.05], [1.0, -0.5, 0.2, -0.1]),
])
def test_error_filter_sos_matches_lfilter(filt):
    sos = error_filter_sos(filt)
    assert sos.ndim == 2 and sos.shape[1] == 6 and np.all(sos[:, 3] == 1.0)
    x = np.random.default_rng(0).normal(size=300)
    assert max_abs(sosfilt(sos, x), lfilter(filt[0], filt[1], x)) <= 1e-12


def test_error_filter_forms():
    sos = np.array([[0.2, 0.1, 0.0, 2.0, -0.5, 0.1]])
    np.testing.assert_allclose(error_filter_sos(sos), sos / 2.0)

    class HasSos:
        pass
    obj = HasSos()
    obj.sos = sos
    np.testing.assert_allclose(error_filter_sos(obj), sos / 2.0)
    lrn = make(ef=sos)
    np.testing.assert_allclose(lrn.error_filter, sos / 2.0)
    assert make().error_filter is None


def test_error_filter_is_applied_to_the_error():
    """With e = (T_R * E), a scalar error sequence teaches exactly what the filtered one does."""
    rng = np.random.default_rng(3)
    P, E = rng.normal(size=(50, 3)), rng.normal(size=50)
    filtered = make(ef=EF, lag=1).run(P, E)
    pre = make(lag=1).run(P, lfilter(*EF, E))
    assert max_abs(filtered, pre) <= 1e-12
    assert max_abs(filtered, make(lag=1).run(P, E)) > 1e-6


@pytest.mark.parametrize("bad,exc", [
    (([1.0], [1.0, -1.5]), ValueError),                 # pole at 1.5
    (([1.0], [1.0, -1.0]), ValueError),                 # pole on the unit circle
    (np.array([[1.0, 0, 0, 1.0, -2.2, 1.21]]), ValueError),
    (np.array([[1.0, 0, 0, 0.0, 0.1, 0.0]]), ValueError),   # a0 = 0
    (np.ones((2, 5)), ValueError),
    (np.ones(6), ValueError),
    (([1.0], [0.0, 1.0]), ValueError),                  # a[0] = 0
    (([0.0, 0.0], [1.0]), ValueError),                  # b all zeros
    (([], [1.0]), ValueError),
    (([1.0, np.nan], [1.0]), ValueError),
    (np.array([["a"] * 6]), TypeError),
    ((["a"], [1.0]), TypeError),
    ("lowpass", TypeError),
])
def test_bad_error_filter(bad, exc):
    bank = FilterBank(3, 4, 3, 10)
    net = Network(12, [5, 3], seed=0)
    before = snapshot(*bank.kernel_args, *net.kernel_args)
    with pytest.raises(exc, match="error_filter"):
        ClosedLoopLearner(bank, net, error_filter=bad)
    assert_same(before, snapshot(*bank.kernel_args, *net.kernel_args))
    ClosedLoopLearner(bank, net)   # neither was taken over by the failed construction


# --- bad input ---------------------------------------------------------------------------------
def test_bad_constructor_arguments():
    bank = FilterBank(3, 4, 3, 10)
    net = Network(12, [5, 3], seed=0)
    before = snapshot(*bank.kernel_args, *net.kernel_args)
    for kw, exc, name in [
        (dict(output_weights=[1.0, 2.0]), ValueError, "output_weights"),
        (dict(output_weights=[1.0, np.nan, 2.0]), ValueError, "output_weights"),
        (dict(output_weights=["a", "b", "c"]), TypeError, "output_weights"),
        (dict(output_weights=np.ones(3, complex)), TypeError, "output_weights"),
        (dict(lag=2), ValueError, "lag"),
        (dict(lag=-1), ValueError, "lag"),
        (dict(lag=1.0), TypeError, "lag"),
        (dict(lag=True), TypeError, "lag"),
    ]:
        with pytest.raises(exc, match=name):
            ClosedLoopLearner(bank, net, **kw)
    with pytest.raises(ValueError, match="n_inputs"):
        ClosedLoopLearner(bank, Network(11, [3], seed=0))
    with pytest.raises(TypeError, match="filterbank"):
        ClosedLoopLearner(object(), net)
    with pytest.raises(TypeError, match="network"):
        ClosedLoopLearner(bank, object())
    assert_same(before, snapshot(*bank.kernel_args, *net.kernel_args))
    owner = ClosedLoopLearner(bank, net)
    with pytest.raises(ValueError, match="filterbank"):
        ClosedLoopLearner(bank, Network(12, [2], seed=0))
    with pytest.raises(ValueError, match="network"):
        ClosedLoopLearner(FilterBank(3, 4, 3, 10), net)
    del owner   # ownership is a weak reference: a dropped learner frees its parts
    import gc
    gc.collect()
    ClosedLoopLearner(bank, net)


BAD_STEP = [
    # predictors, error, exception, argument name
    (np.ones(2), 0.1, ValueError, "predictors"),
    (np.ones(4), 0.1, ValueError, "predictors"),
    (np.ones((3, 1)), 0.1, ValueError, "predictors"),
    (np.ones((1, 3)), 0.1, ValueError, "predictors"),
    (np.ones((1, 1, 3)), 0.1, ValueError, "predictors"),
    (np.ones(0), 0.1, ValueError, "predictors"),
    (np.array([1.0, np.nan, 0.0]), 0.1, ValueError, "predictors"),
    (np.array([1.0, 0.0, np.inf]), 0.1, ValueError, "predictors"),
    (np.array([1.0, 0.0, -np.inf]), np.ones(3), ValueError, "predictors"),
    (np.array(["a", "b", "c"]), 0.1, TypeError, "predictors"),
    (np.array([1, 2, 3], dtype=object), 0.1, TypeError, "predictors"),
    (np.ones(3, dtype=complex), 0.1, TypeError, "predictors"),
    (np.ones(3, dtype=bool), 0.1, TypeError, "predictors"),
    ("abc", 0.1, TypeError, "predictors"),
    (np.ones(3), float("nan"), ValueError, "error"),
    (np.ones(3), float("inf"), ValueError, "error"),
    (np.ones(3), np.float64("-inf"), ValueError, "error"),
    (np.ones(3), np.array([0.1, np.nan, 0.0]), ValueError, "error"),
    (np.ones(3), np.ones(2), ValueError, "error"),
    (np.ones(3), np.ones(4), ValueError, "error"),
    (np.ones(3), np.ones(0), ValueError, "error"),
    (np.ones(3), "0.1", TypeError, "error"),
    (np.ones(3), 1j, TypeError, "error"),
    (np.ones(3), True, TypeError, "error"),
    (np.ones(3), None, TypeError, "error"),
    (np.ones(3), np.array(["a", "b", "c"]), TypeError, "error"),
    (np.ones(3), np.ones(3, dtype=complex), TypeError, "error"),
    (np.ones(3), np.ones(3, dtype=bool), TypeError, "error"),
    (np.ones(3), np.ones(3, dtype=object), TypeError, "error"),
]


@pytest.fixture(params=[(1, None), (0, EF)], ids=["lag1", "lag0-ef"])
def busy_learner(request):
    lag, ef = request.param
    lrn = make(lag=lag, ef=ef, c=np.array([1.0, 3.0, 5.0]))
    rng = np.random.default_rng(4)
    lrn.run(rng.normal(size=(10, 3)), rng.normal(size=10))
    return lrn


@pytest.mark.parametrize("p,e,exc,name", BAD_STEP, ids=[str(i) for i in range(len(BAD_STEP))])
def test_bad_step_leaves_all_state(busy_learner, p, e, exc, name):
    before = all_state(busy_learner)
    with pytest.raises(exc, match=name):
        busy_learner.step(p, e)
    assert_same(before, all_state(busy_learner))
    assert math.isfinite(busy_learner.step(np.ones(3), 0.1))   # and it still works


def test_bad_run_leaves_all_state(busy_learner):
    before = all_state(busy_learner)
    P = np.ones((5, 3))
    for p, e, exc, name in [
        (np.ones((5, 2)), np.ones(5), ValueError, "predictors"),
        (np.ones(5), np.ones(5), ValueError, "predictors"),
        (np.where(np.eye(5, 3) > 0, np.nan, 1.0), np.ones(5), ValueError, "predictors"),
        (P.astype(complex), np.ones(5), TypeError, "predictors"),
        (P, np.ones(4), ValueError, "errors"),
        (P, np.ones((5, 2)), ValueError, "errors"),
        (P, np.ones((5, 3, 1)), ValueError, "errors"),
        (P, np.array([0, 0, np.inf, 0, 0]), ValueError, "errors"),
        (P, np.array(["a"] * 5), TypeError, "errors"),
    ]:
        with pytest.raises(exc, match=name):
            busy_learner.run(p, e)
        assert_same(before, all_state(busy_learner))


# --- divergence ------------------------------------------------------------------------------
def test_divergence_in_step_and_run():
    lrn = make(act="linear", eta=0.5, lag=1, ef=EF)
    lrn.step(np.ones(3), 0.1)
    lrn.step(np.ones(3), 0.1)
    W = snapshot(*lrn.network.weights)
    bank = snapshot(lrn.filterbank.kernel_args[0])
    with pytest.raises(DivergenceError) as info:
        lrn.step(np.ones(3), 1e306)
    assert info.value.layer == 0 and info.value.step == 2
    assert "tick 2" in str(info.value)
    assert_same(W, snapshot(*lrn.network.weights))
    assert_same(bank, snapshot(lrn.filterbank.kernel_args[0]))
    assert K.learner_status(*lrn.kernel_args) == 0        # cleared for the next tick
    assert math.isfinite(lrn.step(np.ones(3), 0.1))
    E = np.array([0.1, 0.1, 1e306, 0.1])
    with pytest.raises(DivergenceError) as info:
        lrn.run(np.ones((4, 3)), E)
    assert info.value.step == 5 and info.value.layer == 0
    assert info.value.actions.shape == (2,) and np.all(np.isfinite(info.value.actions))
    assert lrn.ticks == 5


def test_divergence_of_a_later_layer_via_huge_learning_rate():
    bank = FilterBank.delay_line(3, 1)
    net = Network(3, [2, 1], activation=["tanh", "linear"], learning_rate=[0.1, 1e300], seed=1)
    lrn = ClosedLoopLearner(bank, net, lag=0)
    W = snapshot(*net.weights)
    with pytest.raises(DivergenceError) as info:
        lrn.step(np.ones(3), 50.0)
    assert info.value.layer == 1 and info.value.step == 0
    assert_same(W, snapshot(*net.weights))


def test_output_overflow_is_a_divergence_error():
    bank = FilterBank.delay_line(2, 1)
    net = Network(2, [1], activation="linear", seed=0)
    net.set_weights([np.array([[1e308, 1e308]])])
    lrn = ClosedLoopLearner(bank, net)
    with pytest.raises(DivergenceError) as info:
        lrn.step(np.array([1.0, 1.0]), 0.0)
    assert info.value.layer is None


# --- determinism -------------------------------------------------------------------------------
def test_same_seed_same_actions_bit_for_bit():
    saved = np.random.get_state()
    try:
        _same_seed_same_actions()
    finally:
        np.random.set_state(saved)


def _same_seed_same_actions():
    rng = np.random.default_rng(0)
    P, E = rng.normal(size=(300, 3)), rng.normal(size=300) * 0.3
    a = make(seed=11, ef=EF).run(P, E)
    Network(12, [5, 3], seed=11)       # another network in between
    np.random.seed(0)
    b = make(seed=11, ef=EF).run(P, E)
    c = make(seed=12, ef=EF).run(P, E)
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a, c)


def test_repr():
    assert "ClosedLoopLearner" in repr(make(ef=EF)) and "lag=1" in repr(make())


def test_bad_calls_on_the_owned_network_and_bank_leave_the_learner_state(busy_learner):
    """The bank and network are views into the learner's arrays: their refused calls too
    must leave every array of the learner as it was."""
    before = all_state(busy_learner)
    net, bank = busy_learner.network, busy_learner.filterbank
    W = net.weights
    for bad, exc in (([W[0], np.full_like(W[1], np.inf)], ValueError),
                     ([W[0] + 1, W[1].astype(complex)], TypeError), (W[:1], ValueError)):
        with pytest.raises(exc, match="weights"):
            net.set_weights(bad)
    with pytest.raises(ValueError, match=r"\bu\b"):
        net.forward(np.full(net.n_inputs, np.nan))
    with pytest.raises(ValueError, match="error"):
        net.learn(np.nan)
    with pytest.raises(ValueError, match=r"\bx\b"):
        bank.step([1.0, np.inf, 0.0])
    with pytest.raises(ValueError, match="learning_rate"):
        net.learning_rate = [0.1]
    assert_same(before, all_state(busy_learner))


def test_step_accepts_a_list_of_per_output_errors():
    a, b = make(seed=1), make(seed=1)
    for _ in range(3):
        assert a.step(np.ones(3), [0.1, -0.2, 0.3]) == b.step(np.ones(3), np.array([0.1, -0.2, 0.3]))


def test_lag0_divergence_through_the_fast_path_advances_the_bank_once():
    """A diverging lag-0 tick has already filtered its input; the error must not make
    ``step`` run it a second time (the bank state equals one tick's worth)."""
    import rtcldl

    def build():
        bank = rtcldl.FilterBank(2, 3, 3, 10)
        net = rtcldl.Network(bank.n_outputs, [3, 1], activation="linear", init="ones",
                             learning_rate=1e300, seed=0)
        return rtcldl.ClosedLoopLearner(bank, net, lag=0)

    lrn, ref = build(), build()
    x = np.array([1e5, -2e5])
    with pytest.raises(rtcldl.DivergenceError):
        lrn.step(x, 1e10)
    ref.filterbank.step(x)  # one tick of filtering, nothing else
    np.testing.assert_array_equal(lrn.filterbank.output, ref.filterbank.output)
    assert lrn.ticks == 0


def test_a_dropped_learner_releases_its_bank_and_network_at_once():
    """Ownership is a weak reference, and a learner holds no reference cycle, so the
    bank and network can be handed to a new learner as soon as the old one is gone."""
    import rtcldl

    bank = rtcldl.FilterBank(2, 3, 3, 10)
    net = rtcldl.Network(bank.n_outputs, [2, 1], seed=0)
    first = rtcldl.ClosedLoopLearner(bank, net)
    first.step(np.zeros(2), 0.1)
    with pytest.raises(ValueError, match="already belongs"):
        rtcldl.ClosedLoopLearner(bank, net)
    del first
    second = rtcldl.ClosedLoopLearner(bank, net)  # no gc.collect() needed
    assert second.network is net

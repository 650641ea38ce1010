"""The borrowed argument types of ``rtcldl.kernels._unbox`` and the entry point ``step`` calls.

The compiled wrapper reads NumPy's array struct itself, so these tests check what it
accepts, what it refuses (``TypeError``, nothing run), that it leaks no reference, and that
the kernel behind it computes what the ordinary ``learner_step`` computes, bit for bit.
"""
from __future__ import annotations

import sys

import numpy as np
import pytest

import rtcldl
from rtcldl.kernels import _unbox, internal
from rtcldl.learner import _entry_step

UNBOX = _unbox.UNBOX
needs_unbox = pytest.mark.skipif(not UNBOX, reason="the unbox intrinsics are off")


def make(seed: int = 3) -> rtcldl.ClosedLoopLearner:
    bank = rtcldl.FilterBank(4, 2, 3.0, 10.0, q=0.51)
    net = rtcldl.Network(bank.n_outputs, [5, 3, 1], learning_rate=0.05, seed=seed)
    return rtcldl.ClosedLoopLearner(bank, net)


def test_numpy_struct_offsets_are_what_the_wrapper_reads():
    import numba

    # a compiled build on a little-endian 64-bit CPython with NumPy's documented structs
    assert _unbox.ABI_OK is (not numba.config.DISABLE_JIT)
    assert UNBOX is (_unbox.ABI_OK and "unbox" in rtcldl.kernels.INTRINSICS)


@needs_unbox
def test_the_borrowed_entry_point_computes_learner_step_bit_for_bit():
    rng = np.random.default_rng(0)
    a, b = make(), make()
    entry = _entry_step()
    buf = np.empty(8)
    for t in range(200):
        p = rng.normal(size=4)
        buf[::2] = p  # every other tick through a strided view
        x = buf[::2] if t % 2 else p
        e = float(rng.normal()) * 0.1
        ya = entry(a._packed, x, e)
        yb = internal.learner_step(b._packed, np.ascontiguousarray(x), e)
        assert ya == yb or (ya != ya and yb != yb), t
    np.testing.assert_array_equal(a._packed, b._packed)


@needs_unbox
@pytest.mark.parametrize("bad", [
    np.arange(4), np.arange(4.0, dtype=np.float32), np.arange(4.0, dtype=">f8"),
    np.ones((1, 4)), np.ones((4, 4)), np.zeros(()), np.ones(4, dtype=np.complex128),
    np.zeros(4, dtype=[("a", "f8")]),
])
def test_the_entry_point_refuses_anything_but_a_1d_float64_vector_and_runs_nothing(bad):
    lrn = make()
    lrn.step(np.full(4, 0.1), 0.1)
    before = lrn._packed.copy()
    with pytest.raises(TypeError, match="1-D float64"):
        _entry_step()(lrn._packed, bad, 0.1)
    np.testing.assert_array_equal(lrn._packed, before)


@needs_unbox
def test_borrowed_arguments_leak_no_reference():
    lrn = make()
    x = np.full(4, 0.2)
    entry = _entry_step()
    entry(lrn._packed, x, 0.0)
    rx, rp = sys.getrefcount(x), sys.getrefcount(lrn._packed)
    for _ in range(2000):
        entry(lrn._packed, x, 0.01)
        lrn.step(x, 0.01)
    assert (sys.getrefcount(x), sys.getrefcount(lrn._packed)) == (rx, rp)


@needs_unbox
def test_step_sends_what_the_wrapper_refuses_to_the_converting_path():
    """The same values from an int64, a float32, a big-endian and a strided vector as from the
    plain float64 one; a 2-D array is refused with the converting path's ValueError."""
    base = np.array([0.5, -1.0, 2.0, 0.25])
    want = make().step(base, 0.1)
    ints = np.array([0, -1, 2, 0])
    assert make().step(ints, 0.1) == make().step(ints.astype(np.float64), 0.1)
    for p in (base.astype(">f8"), np.repeat(base, 2)[::2], base.astype(np.float32)):
        assert make().step(p, 0.1) == want
    with pytest.raises(ValueError, match="predictors"):
        make().step(base.reshape(2, 2), 0.1)


@needs_unbox
def test_plain_types_a_borrowed_vector_as_the_ordinary_array():
    from numba import njit, types
    from numba.core.errors import TypingError

    @njit(types.float64(_unbox.CHECKED_A))
    def total(x):
        y = _unbox.plain(x)
        return y.sum() + y[y.shape[0] - 1]

    v = np.arange(6.0)
    assert total(v) == 15.0 + 5.0 and total(v[::2]) == 6.0 + 4.0

    @njit
    def misuse(x):
        return _unbox.plain(x)

    with pytest.raises(TypingError):
        misuse(v)  # plain takes only the borrowed types

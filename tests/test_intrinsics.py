"""The fenced layer (``rtcldl.kernels._intrinsics``) tested directly: borrowed views, vector
loads/stores and fma, the scalar fma, pow2.

Each contract is checked against whatever implementation is active: the LLVM
intrinsics (default), their scalar twins (``RTCLDL_SIMD=0``), or plain Python
(``NUMBA_DISABLE_JIT=1``).
"""
from __future__ import annotations

import math
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from rtcldl.kernels import _intrinsics, _jit
from rtcldl.kernels._intrinsics import pow2, view1d, view1d_i64, view2d
from rtcldl.kernels._jit import kernel

JIT = not numba.config.DISABLE_JIT


# --- views --------------------------------------------------------------------------
@kernel
def _write_through_1d(a, off, n, value):
    v = view1d(a, off, n)
    for i in range(v.shape[0]):
        v[i] = value + i
    return v.shape[0]


@kernel
def _write_through_2d(a, off, n, m):
    v = view2d(a, off, n, m)
    for j in range(n):
        for i in range(m):
            v[j, i] = 10.0 * j + i
    return v.shape[0], v.shape[1], v.strides[0], v.strides[1]


@kernel
def _views_alias(a, off):
    # two views of the same memory see each other's writes
    u = view1d(a, off, 4)
    w = view2d(a, off, 2, 2)
    u[3] = 7.5
    return w[1, 1]


@kernel
def _int_view_sum(layout, off, n):
    v = view1d(layout, off, n)
    t = 0
    for i in range(v.shape[0]):
        t += v[i]
    return t


@pytest.mark.parametrize("off,n", [(0, 0), (0, 1), (0, 5), (3, 4), (7, 5), (12, 0), (11, 1)])
def test_view1d_writes_exactly_its_slice(off, n):
    a = np.full(12, -1.0)
    assert _write_through_1d(a, off, n, 100.0) == n
    want = np.full(12, -1.0)
    want[off:off + n] = 100.0 + np.arange(n)
    np.testing.assert_array_equal(a, want)


@pytest.mark.parametrize("off,n,m", [(0, 3, 4), (2, 2, 5), (5, 1, 7), (12, 0, 3), (0, 4, 3)])
def test_view2d_shape_strides_and_row_major_order(off, n, m):
    a = np.full(12, -1.0)
    shape0, shape1, st0, st1 = _write_through_2d(a, off, n, m)
    assert (shape0, shape1) == (n, m)
    if n > 0:  # an empty view's strides are immaterial (numba's reshape gives (8, 8))
        assert (st0, st1) == (8 * m, 8)
    want = np.full(12, -1.0)
    want[off:off + n * m] = (10.0 * np.arange(n)[:, None] + np.arange(m)).ravel()
    np.testing.assert_array_equal(a, want)


def test_views_of_one_array_alias():
    a = np.zeros(10)
    assert _views_alias(a, 2) == 7.5
    assert a[5] == 7.5 and np.count_nonzero(a) == 1


def test_view1d_of_an_int64_layout():
    lay = np.arange(20, dtype=np.int64)
    assert _int_view_sum(lay, 15, 5) == sum(range(15, 20))


@kernel
def _i64_view_roundtrip(a, off, n):
    v = view1d_i64(a, off, n)
    t = 0
    for i in range(v.shape[0]):
        t += v[i]
        v[i] = -v[i]
    return t, v.shape[0]


@pytest.mark.parametrize("off,n", [(0, 0), (0, 4), (3, 5), (9, 1)])
def test_view1d_i64_reads_and_writes_the_int64_bits_of_its_slice(off, n):
    a = np.zeros(10)
    ints = np.arange(100, 110, dtype=np.int64)
    a.view(np.int64)[:] = ints
    before = a.copy()
    assert _i64_view_roundtrip(a, off, n) == (int(ints[off:off + n].sum()), n)
    want = ints.copy()
    want[off:off + n] *= -1
    np.testing.assert_array_equal(a.view(np.int64), want)          # written through, bit for bit
    outside = np.r_[0:off, off + n:10]
    np.testing.assert_array_equal(a[outside].view(np.int64), before[outside].view(np.int64))


# --- vector loads and stores ---------------------------------------------------
vector = pytest.mark.skipif(JIT and not _intrinsics.VECTOR,
                            reason="vector intrinsics switched off (RTCLDL_SIMD)")


@kernel
def _full_load_store(src, off, dst, doff):
    _intrinsics.vstore_full(dst, doff, _intrinsics.vfma(_intrinsics.vload_full(src, off),
                                                        _intrinsics.vsplat(2.0), _intrinsics.vsplat(1.0)))


@vector
@pytest.mark.parametrize("off", [0, 1, 3])
def test_full_load_and_store_move_exactly_eight_elements(off):
    size = 8 + off + 2
    src = np.arange(1.0, size + 1.0)
    dst = np.full(size, -5.0)
    _full_load_store(src, off, dst, off)
    want = np.full(size, -5.0)
    want[off:off + 8] = 2.0 * src[off:off + 8] + 1.0
    np.testing.assert_array_equal(dst, want)               # eight written, nothing else


@vector
def test_full_load_and_store_flush_with_the_end_of_a_2d_array():
    W = np.arange(16.0).reshape(2, 8)
    out = np.zeros((2, 8))
    _full_load_store(W, 8, out, 8)                         # row 1, the last eight elements
    np.testing.assert_array_equal(out[0], 0.0)
    np.testing.assert_array_equal(out[1], 2.0 * W[1] + 1.0)


@kernel
def _sfma_chain(a, b):
    acc = 0.0
    for i in range(a.shape[0]):
        acc = _intrinsics.sfma(a[i], b[i], acc)
    return acc


@vector
def test_sfma_is_a_left_to_right_chain_of_single_roundings():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=37), rng.normal(size=37)
    if JIT:
        # one rounding per step: (1 + 2^-30)^2 - (1 + 2^-29) = 2^-60 exactly
        x = np.array([1.0 + 2.0 ** -30, 1.0])
        y = np.array([1.0 + 2.0 ** -30, -(1.0 + 2.0 ** -29)])
        assert _sfma_chain(x[::-1].copy(), y[::-1].copy()) == 2.0 ** -60
    # the same numbers as a Python loop that rounds the way the chain does
    want = 0.0
    for ai, bi in zip(a, b):
        want = _round_fma(ai, bi, want) if JIT else ai * bi + want
    assert _sfma_chain(a, b) == want


def _round_fma(a, b, c):
    """``a * b + c`` with one rounding, exactly (Python's fractions)."""
    from fractions import Fraction

    return float(Fraction(a) * Fraction(b) + Fraction(c))


@kernel
def _fma(a, b, c):
    out = np.empty(_intrinsics.WIDTH)
    v = _intrinsics.vfma(_intrinsics.vload_full(a, 0), _intrinsics.vload_full(b, 0),
                         _intrinsics.vload_full(c, 0))
    _intrinsics.vstore_full(out, 0, v)
    return out


@vector
@pytest.mark.skipif(not JIT, reason="Python has no fused multiply-add before 3.13")
def test_vfma_rounds_once():
    # (1 + 2^-30)^2 - (1 + 2^-29) = 2^-60 exactly with one rounding, 0 with two
    a = np.full(8, 1.0 + 2.0 ** -30)
    c = np.full(8, -(1.0 + 2.0 ** -29))
    np.testing.assert_array_equal(_fma(a, a, c), np.full(8, 2.0 ** -60))


# --- pow2 --------------------------------------------------------------------------
@kernel
def _pow2_all(ks, out):
    for i in range(ks.shape[0]):
        out[i] = pow2(ks[i])


def test_pow2_is_exact_over_the_normal_range():
    ks = np.arange(-1022.0, 1024.0)
    out = np.empty_like(ks)
    _pow2_all(ks, out)
    want = np.array([math.ldexp(1.0, int(k)) for k in ks])
    np.testing.assert_array_equal(out, want)
    assert out[0] == 2.2250738585072014e-308 and out[-1] == 8.98846567431158e307


# --- the switch ----------------------------------------------------------------------
@pytest.mark.parametrize("value,want", [
    (None, {"vector", "pow2", "views", "unbox"}), ("1", {"vector", "pow2", "views", "unbox"}),
    ("0", set()),
    ("views, pow2", {"views", "pow2"}), ("vector", {"vector"})])
def test_switch_parsing(value, want):
    assert _jit._intrinsics(value) == want


def test_switch_rejects_unknown_names():
    with pytest.raises(ValueError, match="RTCLDL_SIMD"):
        _jit._intrinsics("avx512")


@pytest.mark.skipif(not JIT, reason="checks the compiled kernels")
def test_switch_off_routes_to_scalar_twins_in_a_fresh_interpreter(tmp_path):
    code = ("from rtcldl.kernels import _jit, _intrinsics as I, primitives as P;"
            "print(sorted(_jit.INTRINSICS), I.VECTOR,"
            " P.backprop_update_c.py_func.__doc__.startswith('``backprop_update`` (``RTCLDL'),"
            " type(I.view1d).__name__, type(I.view1d_i64).__name__, type(I.pow2).__name__)")
    # its own numba cache: the switch is part of the cache stamp, and flipping the shared
    # cache's stamp would make the next run recompile everything
    env = dict(os.environ, RTCLDL_SIMD="0", NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["[]", "False", "True", "CPUDispatcher", "CPUDispatcher", "CPUDispatcher"]

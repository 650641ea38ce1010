"""The fenced layer: numeric building blocks that the kernels take on their contract.

A reader following a tick need not open this file: each name does what its
one-line contract says, has a scalar twin and is tested directly
(``tests/test_intrinsics.py``).  Most rest on numba or LLVM internals, so
``RTCLDL_SIMD`` (read once in ``_jit``) can route each group to its twin:

* finiteness -- ``isfinite``, ``all_finite``, ``absmax``, ``abssum``: tests that
  survive the fastmath flags (always on; plain Python);
* ``views`` -- ``view1d``/``view2d``: slices of a flat array without reference
  counting; ``view1d_i64``: the same, its float64 memory read as int64;
* ``vector`` -- ``vload_full``/``vstore_full``/``vsplat``/``vfma``: eight float64 lanes, and
  ``sfma``, one lane's multiply-add (used by ``primitives.backprop_update_c``; with ``VECTOR``
  False that name is the scalar kernel);
* ``pow2`` -- ``2**k`` from its bits, for ``tanh_``, the libm-free tanh.

With ``RTCLDL_SIMD=0`` (or ``NUMBA_DISABLE_JIT=1``) every group runs its twin
and the results are the same bit for bit; only the speed differs.

Finiteness.  ``x - x != 0`` looks like a NaN/inf test, but with ``reassoc``
LLVM may rewrite ``(a + b) - (a + b)`` to 0 -- and numba's own
``math.isfinite`` is implemented that way, so under our flags an overflowing
weight update passed it (found by the tests).  ``abs(x) <= DBL_MAX`` is one
ordered compare, false for NaN and +-inf, which only ``nnan``/``ninf`` could
fold, and those two flags are never set (``_jit.FASTMATH``).  Kernels use
``isfinite`` below, never ``math.isfinite``.

Views.  A tick cuts a dozen views per layer out of one flat state array.  A
numba slice increments and later decrements its owner's reference count (an
atomic operation); that cost ~150 ns per layer and dominated a small net's
tick.  ``view1d``/``view2d`` build the same views with *no* owner: the
caller's array keeps the memory alive for the kernel call.  Kernel-internal
only, never returned to Python (the public kernels that hand views back use
ordinary slices), no bounds check (the layouts are built and checked in Python).

Vectors.  The robot net's hidden layers are 11 wide.  LLVM's loop vectoriser
starts its vector body at 16 iterations and numba leaves the SLP vectoriser
off, so an 11-long row ran as 8 lanes of epilogue plus 3 scalar iterations.
``vload_full(a, off)`` reads ``a.flat[off:off + 8]`` into eight lanes, ``vstore_full``
writes them back, unmasked: the caller guarantees ``off + 8 <= a.size``; ``a`` is any
C-contiguous float64 array, ``off`` counts elements.  Masked loads and stores (for the
last ``n mod 8`` columns) were tried and removed: on this machine's AMD Zen 3 an 11 x 11
``backprop_update_c`` took ~2x longer with them than with full blocks and a scalar tail.

tanh.  A libm call per neuron is ~8 ns and keeps LLVM from vectorising a
layer's activation loop.  ``tanh_(x)`` uses ``tanh|x| = -m / (2 + m)``,
``m = expm1(-2|x|)``, with ``expm1`` by Cody-Waite reduction ``y = k ln2 + r``,
a degree-13 Taylor polynomial for ``expm1(r)`` (truncation < 1e-17 relative; its inner
degree-11 part by Estrin's scheme, for latency)
and ``expm1(y) = 2^k expm1(r) + (2^k - 1)``; within a few ulp of
``numpy.tanh`` (tested), exact at 0 and +-1, odd, NaN-propagating.
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import COMPILED as _COMPILED, INTRINSICS, kernel

_DBL_MAX = 1.7976931348623157e308
WIDTH = 8
VECTOR = "vector" in INTRINSICS


# --- finiteness ---------------------------------------------------------------------
@kernel
def isfinite(x: float) -> bool:
    """True unless ``x`` is NaN or +-inf (safe under the fastmath flags)."""
    return abs(x) <= _DBL_MAX


@kernel
def all_finite(v) -> bool:
    """True if no entry of 1-D ``v`` is NaN or +-inf."""
    ok = True
    for i in range(v.shape[0]):
        ok &= abs(v[i]) <= _DBL_MAX
    return ok


@kernel
def absmax(v) -> float:
    """``max |v|`` over a 1-D array; NaN if any entry is NaN (inf if any is inf)."""
    m = 0.0
    nan = False
    for i in range(v.shape[0]):
        a = abs(v[i])
        m = max(m, a)
        nan |= math.isnan(a)
    return math.nan if nan else m


@kernel
def abssum(v) -> float:
    """``sum |v|``: an upper bound of ``max |v|`` in one vectorised pass (NaN/inf if any entry is)."""
    t = 0.0
    for i in range(v.shape[0]):
        t += abs(v[i])
    return t


# --- the LLVM building blocks (imported only when some intrinsic is compiled) -------------
if _COMPILED and INTRINSICS:
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.core.datamodel import models
    from numba.extending import intrinsic, register_model
    from numba.np.arrayobj import make_array, populate_array

    _F64 = ir.DoubleType()
    _VEC = ir.VectorType(_F64, WIDTH)
    _I32 = ir.IntType(32)
    _I64 = ir.IntType(64)


# --- borrowed views -------------------------------------------------------------------
if not _COMPILED or "views" not in INTRINSICS:
    @kernel
    def view1d(a, off, n):
        """``a[off:off + n]``."""
        return a[off:off + n]

    @kernel
    def view2d(a, off, n, m):
        """``a[off:off + n*m].reshape(n, m)``."""
        return a[off:off + n * m].reshape((n, m))

    @kernel
    def view1d_i64(a, off, n):
        """``a[off:off + n].view(int64)``."""
        return a[off:off + n].view(np.int64)
else:
    def _borrowed(context, builder, src, rettype, off, shape, strides):
        out = make_array(rettype)(context, builder)
        populate_array(out, data=builder.gep(src.data, [off]),
                       shape=cgutils.pack_array(builder, shape),
                       strides=cgutils.pack_array(builder, strides),
                       itemsize=src.itemsize, meminfo=None, parent=None)
        return out._getvalue()

    def _is_flat(a):
        return isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"

    @intrinsic
    def view1d(typingctx, a, off, n):
        """``a[off:off + n]`` as a borrowed view."""
        if not _is_flat(a):
            return None
        rettype = types.Array(a.dtype, 1, "C")
        sig = rettype(a, types.intp, types.intp)

        def codegen(context, builder, sig, args):
            src = make_array(sig.args[0])(context, builder, args[0])
            return _borrowed(context, builder, src, rettype, args[1], [args[2]], [src.itemsize])

        return sig, codegen

    @intrinsic
    def view2d(typingctx, a, off, n, m):
        """``a[off:off + n*m].reshape(n, m)`` as a borrowed C-contiguous view."""
        if not _is_flat(a):
            return None
        rettype = types.Array(a.dtype, 2, "C")
        sig = rettype(a, types.intp, types.intp, types.intp)

        def codegen(context, builder, sig, args):
            src = make_array(sig.args[0])(context, builder, args[0])
            m = args[3]
            return _borrowed(context, builder, src, rettype, args[1], [args[2], m],
                             [builder.mul(m, src.itemsize), src.itemsize])

        return sig, codegen

    @intrinsic
    def view1d_i64(typingctx, a, off, n):
        """``a[off:off + n].view(int64)`` of a float64 array, as a borrowed view."""
        if not (_is_flat(a) and a.dtype == types.float64):
            return None
        rettype = types.Array(types.int64, 1, "C")
        sig = rettype(a, types.intp, types.intp)

        def codegen(context, builder, sig, args):
            src = make_array(sig.args[0])(context, builder, args[0])
            out = make_array(rettype)(context, builder)
            data = builder.bitcast(builder.gep(src.data, [args[1]]),
                                   context.get_data_type(types.int64).as_pointer())
            populate_array(out, data=data, shape=cgutils.pack_array(builder, [args[2]]),
                           strides=cgutils.pack_array(builder, [src.itemsize]),
                           itemsize=src.itemsize, meminfo=None, parent=None)
            return out._getvalue()

        return sig, codegen


# --- eight lanes ------------------------------------------------------------------------
if not _COMPILED or not VECTOR:
    def vload_full(a, off):
        return a.reshape(-1)[off:off + WIDTH].copy()

    def vstore_full(a, off, v):
        a.reshape(-1)[off:off + WIDTH] = v

    def vsplat(x):
        return np.full(WIDTH, float(x))

    def vfma(a, b, c):
        # Python has no fused multiply-add before 3.13; with JIT off the
        # scalar kernels do not fuse either, so both paths still agree.
        return a * b + c

    def sfma(a, b, c):
        return a * b + c
else:
    class F64x8(types.Type):
        """numba type of an ``<8 x double>`` register value."""

        def __init__(self):
            super().__init__(name="f64x8")

    f64x8 = F64x8()

    @register_model(F64x8)
    class _F64x8Model(models.PrimitiveModel):
        def __init__(self, dmm, fe_type):
            super().__init__(dmm, fe_type, _VEC)

    def _splat(builder, value, vty):
        v = builder.insert_element(ir.Constant(vty, ir.Undefined), value, ir.Constant(_I32, 0))
        return builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(_I32, WIDTH), [0] * WIDTH))

    def _vec_ptr(context, builder, aty, a, off):
        arr = make_array(aty)(context, builder, a)
        return builder.bitcast(builder.gep(arr.data, [off]), _VEC.as_pointer())

    def _is_c_f64(a):
        return isinstance(a, types.Array) and a.layout == "C" and a.dtype == types.float64

    @intrinsic
    def vload_full(typingctx, a, off):
        """Lanes ``a.flat[off:off+8]``, unmasked (``off + 8 <= a.size`` is the caller's duty)."""
        if not _is_c_f64(a):
            return None
        sig = f64x8(a, types.intp)

        def codegen(context, builder, sig, args):
            return builder.load(_vec_ptr(context, builder, sig.args[0], args[0], args[1]), align=8)

        return sig, codegen

    @intrinsic
    def vstore_full(typingctx, a, off, v):
        """Write all eight lanes of ``v`` to ``a.flat[off:off+8]``, unmasked."""
        if not _is_c_f64(a) or v != f64x8:
            return None
        sig = types.none(a, types.intp, f64x8)

        def codegen(context, builder, sig, args):
            builder.store(args[2], _vec_ptr(context, builder, sig.args[0], args[0], args[1]), align=8)
            return context.get_dummy_value()

        return sig, codegen

    @intrinsic
    def vsplat(typingctx, x):
        """All eight lanes equal to ``x``."""
        if not isinstance(x, (types.Float, types.Integer)):
            return None
        sig = f64x8(types.float64)

        def codegen(context, builder, sig, args):
            return _splat(builder, args[0], _VEC)

        return sig, codegen

    @intrinsic
    def vfma(typingctx, a, b, c):
        """``a * b + c`` per lane with one rounding."""
        if not (a == b == c == f64x8):
            return None
        sig = f64x8(f64x8, f64x8, f64x8)

        def codegen(context, builder, sig, args):
            fn = cgutils.get_or_insert_function(builder.module,
                                                ir.FunctionType(_VEC, [_VEC] * 3), "llvm.fma.v8f64")
            return builder.call(fn, args)

        return sig, codegen

    @intrinsic
    def sfma(typingctx, a, b, c):
        """``a * b + c`` of three floats with one rounding, in exactly this grouping: unlike
        ``a * b + c`` written out, a chain of these is never regrouped under ``reassoc``."""
        if not all(isinstance(t, types.Float) for t in (a, b, c)):
            return None
        sig = types.float64(types.float64, types.float64, types.float64)

        def codegen(context, builder, sig, args):
            fn = cgutils.get_or_insert_function(builder.module,
                                                ir.FunctionType(_F64, [_F64] * 3), "llvm.fma.f64")
            return builder.call(fn, args)

        return sig, codegen


# --- pow2 and the libm-free tanh -----------------------------------------------------------
if not _COMPILED or "pow2" not in INTRINSICS:
    @kernel
    def pow2(k):
        """``2.0 ** k`` for integral -1022 <= k <= 1023 (NaN for NaN)."""
        return math.ldexp(1.0, int(k)) if k == k else math.nan
else:
    @intrinsic
    def pow2(typingctx, k):
        """``2.0 ** k`` for integral -1022 <= k <= 1023 (no range check; garbage for NaN,
        which callers mask by multiplying with a NaN)."""
        if not isinstance(k, types.Float):
            return None
        sig = types.float64(types.float64)

        def codegen(context, builder, sig, args):
            biased = builder.add(builder.fptosi(args[0], _I64), ir.Constant(_I64, 1023))
            bits = builder.shl(biased, ir.Constant(_I64, 52))
            return builder.bitcast(bits, _F64)

        return sig, codegen

_LN2_HI = 6.93147180369123816490e-01   # ln 2 with trailing zero bits: k*_LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00


@kernel(inline=True)
def tanh_(x: float) -> float:
    """``tanh(x)``, branch-free so that a loop over it vectorises (see the module docstring)."""
    y = -2.0 * abs(x)
    y = -44.0 if y < -44.0 else y       # tanh is exactly +-1 beyond; keeps 2^k normal; keeps NaN
    kf = np.floor(y * _INV_LN2 + 0.5)   # a float: NaN stays NaN
    r = (y - kf * _LN2_HI) - kf * _LN2_LO
    # p(r) = sum_i r^i / (i + 2)!, i = 0..11, by Estrin's scheme: pairs, then r^2, r^4, r^8
    # (a chain of 4 multiply-adds after r^8 instead of Horner's 11: a layer's last few
    # neurons and a one-neuron output layer are latency-bound)
    r2 = r * r
    r4 = r2 * r2
    r8 = r4 * r4
    q0 = 0.5 + r * (1.0 / 6.0)
    q1 = 1.0 / 24.0 + r * (1.0 / 120.0)
    q2 = 1.0 / 720.0 + r * (1.0 / 5040.0)
    q3 = 1.0 / 40320.0 + r * (1.0 / 362880.0)
    q4 = 1.0 / 3628800.0 + r * (1.0 / 39916800.0)
    q5 = 1.0 / 479001600.0 + r * (1.0 / 6227020800.0)
    s0 = q0 + r2 * q1
    s1 = q2 + r2 * q3
    s2 = q4 + r2 * q5
    p = (s0 + r4 * s1) + r8 * s2
    em_r = (p * r) * r + r              # expm1(r)
    two_k = pow2(kf)
    m = two_k * em_r + (two_k - 1.0)    # expm1(y)
    return math.copysign(-m / (2.0 + m), x)

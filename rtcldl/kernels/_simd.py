"""Eight-lane float64 vectors for the kernels' short inner loops.

The robot net's hidden layers are 11 wide.  LLVM's loop vectoriser only
starts its vector body at 16 iterations (4 lanes x 4 interleaved) and
numba leaves the SLP vectoriser off, so an 11-long row ran as 8 lanes of
epilogue plus 3 scalar iterations, with the loop bookkeeping of all three
parts around every row.  These intrinsics write the vector code out
directly: a row of 11 is one full and one masked load.

* ``vload(a, off, n)`` reads ``a.flat[off:off + min(n, 8)]`` into a vector
  whose lanes ``>= n`` are 0; ``vstore(a, off, n, v)`` writes those lanes
  back.  Both are masked memory operations, so they never touch an element
  outside the ``n`` they are given (safe at the end of any array).
* ``vsplat`` and ``vfma`` (one rounding, ``llvm.fma``).

``a`` is any C-contiguous float64 array; ``off`` counts elements from its
start, with no bounds check (the callers' loops keep ``off + n`` inside).
With ``NUMBA_DISABLE_JIT=1`` the same functions are NumPy code.  ``ENABLED``
is False when ``vector`` is switched off (``RTCLDL_SIMD``, see ``_jit``): then
the kernels use their scalar twins and nothing here is compiled.
"""
from __future__ import annotations

import numba
import numpy as np

from ._jit import INTRINSICS

WIDTH = 8
ENABLED = "vector" in INTRINSICS

if numba.config.DISABLE_JIT or not ENABLED:
    def vload(a, off, n):
        v = np.zeros(WIDTH)
        k = max(0, min(n, WIDTH))
        v[:k] = a.reshape(-1)[off:off + k]
        return v

    def vstore(a, off, n, v):
        k = max(0, min(n, WIDTH))
        a.reshape(-1)[off:off + k] = v[:k]

    def vsplat(x):
        return np.full(WIDTH, float(x))

    def vfma(a, b, c):
        # Python has no fused multiply-add before 3.13; with JIT off the
        # scalar kernels do not fuse either, so both paths still agree.
        return a * b + c
else:
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.core.datamodel import models
    from numba.extending import intrinsic, register_model
    from numba.np.arrayobj import make_array

    _F64 = ir.DoubleType()
    _VEC = ir.VectorType(_F64, WIDTH)
    _I32 = ir.IntType(32)
    _I64 = ir.IntType(64)
    _MASK = ir.VectorType(ir.IntType(1), WIDTH)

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

    def _lanes_below(builder, n):
        lanes = ir.Constant(ir.VectorType(_I64, WIDTH), list(range(WIDTH)))
        return builder.icmp_signed("<", lanes, _splat(builder, n, ir.VectorType(_I64, WIDTH)))

    def _vec_ptr(context, builder, aty, a, off):
        arr = make_array(aty)(context, builder, a)
        return builder.bitcast(builder.gep(arr.data, [off]), _VEC.as_pointer())

    def _masked(builder, kind, ptr_type, fnty):
        # Intrinsic names carry the pointer type: "p0v8f64" for typed
        # pointers (LLVM 14), "p0" for opaque ones.
        p = "p0" if str(ptr_type) == "ptr" else "p0v8f64"
        return cgutils.get_or_insert_function(builder.module, fnty, f"llvm.masked.{kind}.v8f64.{p}")

    def _is_c_f64(a):
        return isinstance(a, types.Array) and a.layout == "C" and a.dtype == types.float64

    @intrinsic
    def vload(typingctx, a, off, n):
        """Lanes ``a.flat[off:off+n]`` (at most 8), zero beyond ``n``."""
        if not _is_c_f64(a):
            return None
        sig = f64x8(a, types.intp, types.intp)

        def codegen(context, builder, sig, args):
            ptr = _vec_ptr(context, builder, sig.args[0], args[0], args[1])
            fn = _masked(builder, "load", ptr.type,
                         ir.FunctionType(_VEC, [ptr.type, _I32, _MASK, _VEC]))
            return builder.call(fn, [ptr, ir.Constant(_I32, 8), _lanes_below(builder, args[2]),
                                     ir.Constant(_VEC, None)])

        return sig, codegen

    @intrinsic
    def vstore(typingctx, a, off, n, v):
        """Write lanes ``< n`` of ``v`` to ``a.flat[off:off+n]``."""
        if not _is_c_f64(a) or v != f64x8:
            return None
        sig = types.none(a, types.intp, types.intp, f64x8)

        def codegen(context, builder, sig, args):
            ptr = _vec_ptr(context, builder, sig.args[0], args[0], args[1])
            fn = _masked(builder, "store", ptr.type,
                         ir.FunctionType(ir.VoidType(), [_VEC, ptr.type, _I32, _MASK]))
            builder.call(fn, [args[3], ptr, ir.Constant(_I32, 8), _lanes_below(builder, args[2])])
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

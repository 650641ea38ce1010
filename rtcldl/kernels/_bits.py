"""``pow2(k)``: 2**k for an integral float k in the normal range, built from its bits.

``math.ldexp`` is a libm call that stops LLVM from vectorising a loop; writing
the exponent field directly is one shift and one bitcast.  With
``NUMBA_DISABLE_JIT=1``, or with ``pow2`` switched off (``RTCLDL_SIMD``, see
``_jit``), it is ``math.ldexp`` (the same numbers: both are exact).
"""
from __future__ import annotations

import math

import numba

from ._jit import INTRINSICS, kernel

if numba.config.DISABLE_JIT or "pow2" not in INTRINSICS:
    @kernel
    def pow2(k):
        """``2.0 ** k`` for integral -1022 <= k <= 1023 (NaN for NaN)."""
        return math.ldexp(1.0, int(k)) if k == k else math.nan
else:
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def pow2(typingctx, k):
        """``2.0 ** k`` for integral -1022 <= k <= 1023 (no range check; garbage for NaN,
        which callers mask by multiplying with a NaN)."""
        if not isinstance(k, types.Float):
            return None
        sig = types.float64(types.float64)

        def codegen(context, builder, sig, args):
            i64 = ir.IntType(64)
            biased = builder.add(builder.fptosi(args[0], i64), ir.Constant(i64, 1023))
            bits = builder.shl(biased, ir.Constant(i64, 52))
            return builder.bitcast(bits, ir.DoubleType())

        return sig, codegen

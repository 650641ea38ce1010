"""Borrowed views into a flat state array: ``view1d`` and ``view2d``.

A kernel tick cuts a dozen views per layer out of one flat state array.  A
numba slice is a new array that increments and later decrements its owner's
reference count, an atomic operation; that bookkeeping cost ~150 ns per layer
and dominated a small network's tick (measured on this machine).  These
intrinsics build the same views with *no* owner: the caller's array keeps the
memory alive for the duration of the kernel call.  They are for use inside
kernels only and must never be returned to Python; the public kernels that
hand views back (``bank_output``, ``network_output``, ...) use ordinary
slices.  There is no bounds check: the layouts that feed them are built and
checked in Python.  With ``NUMBA_DISABLE_JIT=1``, or with ``views`` switched
off (``RTCLDL_SIMD``, see ``_jit``), they are ordinary slices.
"""
from __future__ import annotations

import numba

from ._jit import INTRINSICS, kernel

if numba.config.DISABLE_JIT or "views" not in INTRINSICS:
    @kernel
    def view1d(a, off, n):
        """``a[off:off + n]``."""
        return a[off:off + n]

    @kernel
    def view2d(a, off, n, m):
        """``a[off:off + n*m].reshape(n, m)``."""
        return a[off:off + n * m].reshape((n, m))
else:
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic
    from numba.np.arrayobj import make_array, populate_array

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

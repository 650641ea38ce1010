"""Borrowed arguments: float64 vectors handed to a compiled entry point without numba's MemInfo.

A fenced leaf, like ``_intrinsics``: one contract per name, a fallback when the group is
off (``RTCLDL_SIMD`` group ``unbox``), tested directly (``tests/test_unbox.py``).

numba unboxes an array argument with ``NRT_adapt_ndarray_from_python``. That allocates a
MemInfo for the call and releases it afterwards, about 40 ns per array here
(``bench/call_boundary.py``). It checks only the element size: an int64 vector is read as
float64 bits, and a 2-D array given to a 1-D parameter overruns the wrapper's stack. The
types here read NumPy's array struct directly and fill a *borrowed* array struct, with no
MemInfo; the caller's reference keeps the array alive for the call. The fields read are
``data``, ``nd``, ``dimensions``, ``strides`` and ``descr``, and in the descr ``byteorder``
and ``type_num``. They are part of NumPy's ABI (unchanged from 1.7 to 2.x), and
``ABI_OK`` checks their offsets at import against live arrays with ``ctypes``. If any
differs, the group is off.

* ``BORROWED_C``: a C-contiguous float64 vector the caller owns (the learner's packed
  buffer). It is not checked.
* ``CHECKED_A``: a float64 vector of any stride. The unboxer refuses it with ``TypeError``
  unless it has one dimension and the native float64 dtype. The caller must first check that
  it *is* an ``ndarray`` (``x.__class__ is numpy.ndarray``), because the struct is read
  before anything else.
* ``plain(a)`` gives either one as the ordinary array type, at no cost. The kernel body
  after it is the ordinary specialisation, so no other kernel is compiled again for these
  types.

These types are for entry points called from Python only (``_jit.entry``); a kernel never
returns them.
"""
from __future__ import annotations

import sys

import numpy as np

from ._jit import COMPILED, INTRINSICS

# PyArrayObject_fields and PyArray_Descr, 64-bit: byte offsets of the fields read
_DATA, _ND, _DIMS, _STRIDES, _DESCR = 16, 24, 32, 40, 56
_BYTEORDER, _TYPE_NUM = 26, 28
_NPY_DOUBLE = 12


def _abi_ok() -> bool:
    """True if NumPy's structs have the fields at the offsets above (read back with ctypes)."""
    import ctypes

    if sys.byteorder != "little" or ctypes.sizeof(ctypes.c_void_p) != 8:
        return False

    def at(obj, off, ctype):
        return ctype.from_address(id(obj) + off).value

    a = np.zeros(7)[::3]
    dims, strides = at(a, _DIMS, ctypes.c_void_p), at(a, _STRIDES, ctypes.c_void_p)
    descr_ok = all(
        at(np.dtype(t), _TYPE_NUM, ctypes.c_int) == num
        and at(np.dtype(t), _BYTEORDER, ctypes.c_char) == order
        for t, num, order in ((np.float64, _NPY_DOUBLE, b"="), (">f8", _NPY_DOUBLE, b">"),
                              (np.float32, 11, b"="), (np.int64, 7, b"=")))
    return (at(a, _DATA, ctypes.c_void_p) == a.ctypes.data and at(a, _ND, ctypes.c_int) == 1
            and ctypes.c_ssize_t.from_address(dims).value == 3
            and ctypes.c_ssize_t.from_address(strides).value == 24
            and at(a, _DESCR, ctypes.c_void_p) == id(a.dtype) and descr_ok)


ABI_OK: bool = COMPILED and _abi_ok()
UNBOX: bool = ABI_OK and "unbox" in INTRINSICS

if not UNBOX:
    BORROWED_C = CHECKED_A = None

    def plain(a):
        return a
else:
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.core.datamodel import models
    from numba.extending import NativeValue, intrinsic, register_model, unbox

    _I8 = ir.IntType(8)
    _I32 = ir.IntType(32)
    _I64 = ir.IntType(64)

    class BorrowedVector(types.Array):
        """numba type of a borrowed 1-D float64 argument; ``checked``: refuse anything else."""

        def __init__(self, layout: str, checked: bool):
            self.checked = checked
            super().__init__(types.float64, 1, layout,
                             name=f"borrowed_f64vec_{layout}{'_checked' if checked else ''}")

        @property
        def key(self):
            return super().key + (self.checked,)

    register_model(BorrowedVector)(models.ArrayModel)

    BORROWED_C = BorrowedVector("C", checked=False)
    CHECKED_A = BorrowedVector("A", checked=True)

    def _load(builder, base, off, ty):
        ptr = builder.gep(base, [ir.Constant(_I64, off)])
        return builder.load(builder.bitcast(ptr, ty.as_pointer()))

    @unbox(BorrowedVector)
    def _unbox_borrowed(typ, obj, c):
        b = c.builder
        base = b.bitcast(obj, _I8.as_pointer())
        if typ.checked:
            descr = _load(b, base, _DESCR, _I8.as_pointer())
            ok = b.and_(
                b.icmp_signed("==", _load(b, base, _ND, _I32), ir.Constant(_I32, 1)),
                b.and_(b.icmp_signed("==", _load(b, descr, _TYPE_NUM, _I32),
                                     ir.Constant(_I32, _NPY_DOUBLE)),
                       b.icmp_signed("!=", _load(b, descr, _BYTEORDER, _I8), ir.Constant(_I8, ord(">")))))
        else:
            ok = cgutils.true_bit
        ary = c.context.make_array(typ)(c.context, b)
        with b.if_then(ok, likely=True):  # dimensions[0] exists only for nd >= 1
            n = b.load(_load(b, base, _DIMS, _I64.as_pointer()))
            ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
            ary.parent = obj
            ary.nitems = n
            ary.itemsize = ir.Constant(_I64, 8)
            ary.data = b.bitcast(_load(b, base, _DATA, _I8.as_pointer()), ary.data.type)
            ary.shape = cgutils.pack_array(b, [n])
            ary.strides = cgutils.pack_array(b, [b.load(_load(b, base, _STRIDES, _I64.as_pointer()))])
        failed = b.not_(ok)
        with b.if_then(failed, likely=False):
            c.pyapi.err_set_string("PyExc_TypeError", "expected a 1-D float64 array")
        return NativeValue(ary._getvalue(), is_error=failed)

    @intrinsic
    def plain(typingctx, a):
        """``a`` as the ordinary ``Array(float64, 1, layout)`` (the same struct)."""
        if not isinstance(a, BorrowedVector):
            return None
        sig = types.Array(types.float64, 1, a.layout)(a)

        def codegen(context, builder, sig, args):
            context.nrt.incref(builder, sig.return_type, args[0])  # a no-op: no MemInfo
            return args[0]

        return sig, codegen

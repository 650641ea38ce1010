"""The one place where rtcldl's kernels get their compiler flags and intrinsic switch.

``FASTMATH`` lets LLVM reassociate and contract sums (so dot products
vectorise) but keeps NaN/Inf semantics: ``nnan``/``ninf`` are left out on
purpose, because the kernels detect non-finite inputs and diverging weights
with ordered-compare tests (``_intrinsics.isfinite``) that those two flags would fold away.

``INTRINSICS`` is the set of hand-written LLVM intrinsics in use, read once
from the environment variable ``RTCLDL_SIMD`` when ``rtcldl`` is imported:

* unset or ``1``: all of them -- ``vector`` (eight-lane loads/stores/fma), ``pow2`` (for
  the libm-free tanh) and ``views`` (borrowed views), all in ``_intrinsics``, and ``unbox``
  (``_unbox``: the step's array arguments unboxed as borrowed views, checked in the compiled
  wrapper);
* ``0``: none; every vector path runs its scalar twin, ``pow2`` is
  ``math.ldexp`` and the views are ordinary slices.  The results are the same
  bit for bit (tested); only the speed differs.  This is the way out if a
  numba release breaks the internals the intrinsics rest on;
* a comma-separated subset, e.g. ``views,pow2``: only those (for measuring
  each intrinsic's share of a tick).

Changing the switch recompiles the kernels once (the cache stamp includes it).
"""
from __future__ import annotations

import os

import numba
from numba import njit

FASTMATH: frozenset[str] = frozenset({"nsz", "arcp", "contract", "afn", "reassoc"})

_ALL_INTRINSICS = ("vector", "pow2", "views", "unbox")


def _intrinsics(value: str | None) -> frozenset[str]:
    """Parse ``RTCLDL_SIMD`` (see the module docstring)."""
    value = "1" if value is None else value.strip()
    if value in ("", "1"):
        return frozenset(_ALL_INTRINSICS)
    if value == "0":
        return frozenset()
    parts = frozenset(p.strip() for p in value.split(",") if p.strip())
    unknown = parts - set(_ALL_INTRINSICS)
    if unknown:
        raise ValueError(f"RTCLDL_SIMD: unknown intrinsics {sorted(unknown)}; use 0, 1 or a "
                         f"comma-separated subset of {list(_ALL_INTRINSICS)}")
    return parts


INTRINSICS: frozenset[str] = _intrinsics(os.environ.get("RTCLDL_SIMD"))
#: False under ``NUMBA_DISABLE_JIT=1``: then no intrinsic exists and every group runs its twin.
COMPILED: bool = not numba.config.DISABLE_JIT


def kernel(fn=None, *, inline: bool = False, strict: bool = False):
    """Compile ``fn`` as an rtcldl kernel: nopython, cached, shared flags.

    ``strict=True`` compiles ``fn`` with no fastmath flag at all (IEEE arithmetic,
    as Python's floats): for code that must equal a Python or C twin bit for bit,
    such as the episode engine's plant (``rtcldl.sim._episode_kernel``), where a
    contracted multiply-add or a reassociated quotient changes the last bit and
    a closed loop on the edge of stability turns that into a different trial.
    The kernels it calls keep their own flags.

    ``inline=True`` inlines the kernel into its callers at numba's IR level
    (``inline="always"``).  It is for small branchy helpers: LLVM did not
    inline the divergence check, whose call (arrays passed as bundles of
    fields, an exception flag checked on return) measured ~90 ns per layer
    against ~10 ns inlined.  Loop kernels stay out-of-line: inlining them at IR
    level made the forward pass twice as slow (measured).  ``nogil`` is left
    off: releasing the GIL costs ~60 ns per call from Python, and the kernels
    are meant for one control thread.
    """
    # error_model="numpy": x/0 gives inf/NaN instead of raising.  Python's model
    # puts a zero test before every division, and that branch alone kept the
    # tanh loop from vectorising (measured 7 ns -> see _intrinsics.tanh_).
    opts = _options(inline, strict)
    if fn is None:
        return lambda f: njit(**opts)(f)
    return njit(**opts)(fn)


def _options(inline: bool = False, strict: bool = False) -> dict:
    """numba's options for every rtcldl kernel (``kernel`` and ``exact``)."""
    return dict(cache=True, fastmath=False if strict else set(FASTMATH), error_model="numpy",
                inline="always" if inline else "never")


def exact(dispatcher, signature):
    """A second dispatcher of ``dispatcher``'s kernel that has exactly ``signature`` and
    compiles nothing else: a call with other argument types raises numba's ``TypeError``
    (it does not convert arrays, nor compile a new specialisation).

    For the one per-tick call from Python (``ClosedLoopLearner.step``): numba's own type
    check of the arguments is cheaper than checking their flags in Python (measured), and
    a caller catches the ``TypeError`` to take its converting path.  Same flags, same
    cache as ``kernel``.  With ``NUMBA_DISABLE_JIT=1`` there is no compiled kernel to type the
    arguments, so every call raises that ``TypeError`` and the caller's converting path runs.
    """
    if not hasattr(dispatcher, "py_func"):  # NUMBA_DISABLE_JIT=1: a plain function
        return _no_exact
    return njit(signature, **_options())(dispatcher.py_func)


def _no_exact(*args):
    raise TypeError("no compiled kernel (NUMBA_DISABLE_JIT=1): take the converting path")


def entry(dispatcher, signature):
    """The compiled entry point of ``dispatcher``'s kernel for exactly ``signature``, to call
    *without* numba's dispatcher; the caller must have checked every argument's type.

    numba's dispatcher resolves the argument types on every call: ~0.18 us of a call
    from Python with three arguments, against ~0.06 us for the compiled wrapper alone
    (measured, ``bench/call_boundary.py``).  The wrapper converts each argument to the type
    in ``signature`` and checks little: an array's element size, not its dtype or number
    of dimensions (a 2-D array handed to a 1-D parameter overruns the wrapper's stack).
    So this is for one call site that has checked its arguments in Python
    (``ClosedLoopLearner.step``).  Falls back to the exact dispatcher if numba's compile
    result has no ``entry_point``, and to the plain function under ``NUMBA_DISABLE_JIT=1``.
    """
    if not hasattr(dispatcher, "py_func"):  # NUMBA_DISABLE_JIT=1: a plain function
        return dispatcher
    disp = exact(dispatcher, signature)
    cres = disp.overloads.get(disp.signatures[0])
    return getattr(cres, "entry_point", None) or disp

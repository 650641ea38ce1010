"""The one place where rtcldl's kernels get their compiler flags.

``FASTMATH`` lets LLVM reassociate and contract sums (so dot products
vectorise) but keeps NaN/Inf semantics: ``nnan``/``ninf`` are left out on
purpose, because the kernels detect non-finite inputs and diverging weights
with ``x != x`` style tests that those two flags would fold away.
"""
from __future__ import annotations

from numba import njit

FASTMATH: frozenset[str] = frozenset({"nsz", "arcp", "contract", "afn", "reassoc"})


def kernel(fn=None, *, inline: bool = False):
    """Compile ``fn`` as an rtcldl kernel: nopython, cached, shared flags.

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
    # tanh loop from vectorising (measured 7 ns -> see activations.py).
    opts = dict(cache=True, fastmath=set(FASTMATH), error_model="numpy",
                inline="always" if inline else "never")
    if fn is None:
        return lambda f: njit(**opts)(f)
    return njit(**opts)(fn)

"""The one place where rtcldl's kernels get their compiler flags.

``FASTMATH`` lets LLVM reassociate and contract sums (so dot products
vectorise) but keeps NaN/Inf semantics: ``nnan``/``ninf`` are left out on
purpose, because the kernels detect non-finite inputs and diverging weights
with ``x != x`` style tests that those two flags would fold away.
"""
from __future__ import annotations

from numba import njit

FASTMATH: frozenset[str] = frozenset({"nsz", "arcp", "contract", "afn", "reassoc"})


def kernel(fn):
    """Compile ``fn`` as an rtcldl kernel: nopython, cached, shared flags.

    ``nogil`` is left off: releasing the GIL costs ~60 ns per call from Python,
    which is 5 % of a tick, and the kernels are meant for one control thread.
    """
    return njit(cache=True, fastmath=set(FASTMATH))(fn)

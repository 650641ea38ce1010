"""Argument validation shared by the public classes.

Every helper raises ``TypeError`` for the wrong kind of value and
``ValueError`` for the wrong shape or a non-finite number, and names the
argument, so a caller sees which of its inputs was wrong.
"""
from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

F64 = np.dtype(np.float64)

#: The one finiteness test of Python code (kernels use ``rtcldl.kernels._intrinsics.isfinite``,
#: which survives the fastmath flags).  False for NaN and +-inf.
isfinite = math.isfinite


def as_float_array(value: Any, name: str, ndim: int | None = None,
                   shape: tuple | None = None, finite: bool = True) -> np.ndarray:
    """Return ``value`` as a C-contiguous float64 array (a copy only if needed)."""
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must be numeric, got {type(value).__name__}")
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name} could not be read as an array: {exc}") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must have a real numeric dtype, got {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=F64)
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    if shape is not None:
        want = tuple(shape)
        if len(want) != arr.ndim or any(w is not None and w != s for w, s in zip(want, arr.shape)):
            shown = tuple("any" if w is None else w for w in want)
            raise ValueError(f"{name} must have shape {shown}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def as_float(value: Any, name: str, finite: bool = True) -> float:
    """Return ``value`` as a Python float; bools and non-numbers are refused."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        if isinstance(value, np.ndarray) and value.size == 1 and value.dtype.kind in "iuf":
            value = value.reshape(()).item()
        else:
            raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    out = float(value)
    if finite and not np.isfinite(out):
        raise ValueError(f"{name} must be finite, got {out}")
    return out


def as_error(value: Any, n_out: int, name: str = "error", finite: bool = True) -> np.ndarray:
    """A closed-loop error as a float64 array of length 1 (broadcast) or ``n_out``.

    A scalar, a 0-d or a length-1 array is one error for every output; a list,
    a tuple or a 1-D array of another length must have ``n_out`` entries.
    """
    if isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.ndim == 1
                                             and value.size != 1):
        return as_float_array(value, name, shape=(n_out,), finite=finite)
    return np.array([as_float(value, name, finite=finite)])


def as_int(value: Any, name: str, minimum: int | None = None) -> int:
    """Return ``value`` as an int, refusing bools, floats and values below ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    out = int(value)
    if minimum is not None and out < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {out}")
    return out


def per_layer(value: Any, n: int, name: str, convert) -> list:
    """Broadcast a scalar to ``n`` layers, or check a sequence has ``n`` entries."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        return [convert(value, name)] * n
    items = list(value)
    if len(items) != n:
        raise ValueError(f"{name} must be one value or {n} values (one per layer), got {len(items)}")
    return [convert(v, f"{name}[{i}]") for i, v in enumerate(items)]


def as_sos(value: Any, name: str) -> np.ndarray:
    """Check an SOS array (``(n, 6)``, scipy layout) and normalise every row to ``a0 = 1``."""
    sos = as_float_array(value, name, ndim=2)
    if sos.shape[1] != 6 or sos.shape[0] < 1:
        raise ValueError(f"{name} must have shape (n_sections, 6), got {sos.shape}")
    if np.any(sos[:, 3] == 0.0):
        raise ValueError(f"{name}: a0 (column 3) must be non-zero in every row")
    return np.ascontiguousarray(sos / sos[:, 3:4])


def pole_magnitudes(sos: np.ndarray) -> np.ndarray:
    """Largest pole magnitude of each SOS row."""
    return np.array([np.max(np.abs(np.roots(row[3:])), initial=0.0) for row in sos])

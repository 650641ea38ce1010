"""State of the gradient-following learner (``ClosedLoopLearner(loop_response=h)``).

The learner follows the true gradient of ``J = 1/2 sum_t E_t^2`` through a
model of the reflex loop, ``h[k] = dE_t/dA_P(t-k)`` (``k = 0..K-1``; the first
``K`` samples of ``T_R``'s impulse response, ``rtcldl.zspace.loop_response``):

    dJ/dw = sum_s e~_s dA_P(s)/dw,      e~_s = sum_{k<K} h_k E_{s+k}

``e~_s`` needs the error ``K-1`` ticks after the pass of tick ``s``, so the
learner holds the last ``K`` forward passes and back-propagates ``-e~_s c``
(``c`` the output weights) through the pass of tick ``s = t-K+1`` at tick
``t``, against the current weights (the delayed adjoint). The update of a pass
is therefore applied ``K-1`` ticks after it ran (``K-2`` ticks later than
``T_R = 1`` with ``lag=1``); for a tiny learning rate the accumulated update
is the gradient of J. One back-propagation per tick.

``adjoint="incremental"`` spends each error at once: at tick ``t`` it
back-propagates ``-h_j E_t c`` through each stored pass of tick ``t-j``
(``j`` with ``h_j != 0``), so it adds no delay beyond the loop's own, at up to
``K`` back-propagations per tick (for a one-layer linear network this is the
filtered-x rule). The two modes sum to the same gradient; the delayed one
needs a smaller learning rate where ``K`` is long (delayed updates).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from . import kernels as _k
from ._checks import F64, as_float, as_float_array
from .errors import DivergenceError
from .kernels import adjoint as A, layout as L

_ndarray = np.ndarray


def _fields(K: int, P: int, n_out: int) -> list[tuple[str, tuple[int, ...]]]:
    """The adjoint state, declared once: (name, shape); offsets follow in this order."""
    return [("h", (K,)), ("errors", (K,)), ("ring", (K, P)), ("e", (n_out,)), ("c", (n_out,)),
            ("count", (1,)), ("status", (1,))]


#: ``adjoint=`` of ClosedLoopLearner: when the error E_t is spent.
MODES = {"delayed": A.MODE_DELAYED, "incremental": A.MODE_INCREMENTAL}


def check_mode(mode: Any) -> str:
    if not isinstance(mode, str) or mode not in MODES:
        raise ValueError(f"adjoint must be one of {tuple(MODES)}, got {mode!r}")
    return mode


def check_loop_response(h: Any, lag: int) -> np.ndarray:
    """Validate ``loop_response``: finite 1-D, not all zero; ``h[0] = 0`` and ``K >= 2`` with ``lag=1``."""
    arr = as_float_array(h, "loop_response", ndim=1)
    if arr.size < 1 or not np.any(arr):
        raise ValueError("loop_response must have at least one non-zero sample")
    if lag == 1:
        if arr.size < 2:
            raise ValueError("loop_response needs K >= 2 samples with lag=1 (the action of tick t "
                             "first changes E at t+1)")
        if arr[0] != 0.0:
            raise ValueError(f"loop_response[0] must be 0 with lag=1 (A_P(t) cannot change E_t), got {arr[0]!r}")
    return np.ascontiguousarray(arr, dtype=F64)


def _segments(network) -> list[tuple[int, int]]:
    """``(offset, length)`` in the network's state of its input and each layer's ``s`` and ``y``."""
    ns, nl = network.kernel_args
    base = ns.__array_interface__["data"][0]

    def seg(view) -> tuple[int, int]:
        off = (view.__array_interface__["data"][0] - base) // ns.itemsize
        return int(off), int(view.size)

    out = [seg(_k.layer_input(ns, nl, 0))]
    for l in range(network.n_layers):
        _, _, s, y, _, _ = _k.layer_views(ns, nl, l)
        out += [seg(s), seg(y)]
    merged: list[list[int]] = []
    for off, n in out:  # adjacent blocks become one copy
        if merged and merged[-1][0] + merged[-1][1] == off:
            merged[-1][1] += n
        else:
            merged.append([off, n])
    return [(o, n) for o, n in merged]


class AdjointState:
    """Ring of the last ``K`` forward passes and errors, and the kernel calls of one learner.

    Owned by a :class:`rtcldl.ClosedLoopLearner`; not constructed directly.
    """

    def __init__(self, learner_state: np.ndarray, learner_layout: np.ndarray, network, output_weights: np.ndarray,
                 h: np.ndarray, lag: int, learning_index: int, ticks_index: int, mode: str = "delayed"):
        K, n_out = h.size, network.n_outputs
        segs = _segments(network)
        P = sum(n for _, n in segs)
        offs, o = {}, 0
        for name, shape in _fields(K, P, n_out):
            offs[name] = o
            o += int(np.prod(shape))
        state = np.zeros(o)
        lay = np.zeros(A.ADJ_HDR + 2 * len(segs), dtype=np.int64)
        for idx, val in ((A.ADJ_K, K), (A.ADJ_P, P), (A.ADJ_NSEG, len(segs)), (A.ADJ_LAG, lag),
                         (A.ADJ_NOUT, n_out), (A.ADJ_OFF_H, offs["h"]), (A.ADJ_OFF_ERR, offs["errors"]),
                         (A.ADJ_OFF_RING, offs["ring"]), (A.ADJ_OFF_E, offs["e"]), (A.ADJ_OFF_C, offs["c"]),
                         (A.ADJ_OFF_COUNT, offs["count"]), (A.ADJ_OFF_STATUS, offs["status"]),
                         (A.ADJ_LEARNING, learning_index), (A.ADJ_TICKS, ticks_index),
                         (A.ADJ_MODE, MODES[mode])):
            lay[idx] = val
        for g, (off, n) in enumerate(segs):
            lay[A.ADJ_HDR + 2 * g], lay[A.ADJ_HDR + 2 * g + 1] = off, n
        state[offs["h"]:offs["h"] + K] = h
        state[offs["c"]:offs["c"] + n_out] = output_weights
        self.state, self.layout = state, lay
        self._offs = offs
        self._lstate, self._llayout = learner_state, learner_layout
        self._m = None
        self._n_out = n_out
        self.mode = mode

    @property
    def K(self) -> int:
        return int(self.layout[A.ADJ_K])

    @property
    def h(self) -> np.ndarray:
        o = self._offs["h"]
        return self.state[o:o + self.K].copy()

    def step(self, predictors: Any, error: Any) -> float:
        """``ClosedLoopLearner.step`` in gradient-following mode (scalar error only)."""
        x = predictors
        if x.__class__ is not _ndarray or x.dtype is not F64 or x.ndim != 1:
            x = as_float_array(x, "predictors", ndim=1, finite=False)
        if not isinstance(error, float):
            error = self._scalar(error)
        a = A.adjoint_tick(self._lstate, self._llayout, self.state, self.layout, x, error)
        if a - a != 0.0:
            self._raise(x, error)
        return a

    def run(self, predictors: Any, errors: Any, n_channels: int) -> np.ndarray:
        """``ClosedLoopLearner.run`` in gradient-following mode: ``(T, m)`` predictors, ``(T,)`` errors."""
        P = as_float_array(predictors, "predictors", shape=(None, n_channels))
        E = as_float_array(errors, "errors")
        if E.ndim == 2 and E.shape[1] == 1:
            E = E[:, 0]
        if E.ndim != 1 or E.shape[0] != P.shape[0]:
            raise ValueError(f"errors must have shape ({P.shape[0]},) with loop_response (one loop error "
                             f"per tick), got {np.shape(errors)}")
        E = np.ascontiguousarray(E)
        out = np.empty(P.shape[0])
        done = A.adjoint_run(self._lstate, self._llayout, self.state, self.layout, P, E, out)
        if done < P.shape[0]:
            try:
                self._raise(P[done], float(E[done]))
            except DivergenceError as exc:
                exc.actions = out[:done].copy()
                raise
        return out

    @staticmethod
    def _scalar(error: Any) -> float:
        if isinstance(error, (list, tuple)) or (isinstance(error, np.ndarray) and error.size != 1):
            raise ValueError(f"error must be a scalar with loop_response (the loop's error E_t), "
                             f"got shape {np.shape(error)}")
        return as_float(error, "error", finite=False)

    def _raise(self, x: np.ndarray, error: float) -> None:
        st = _k.learner_check(self._lstate, self._llayout, x, np.array([error]))
        if st == L.ERR_X_SHAPE:
            raise ValueError(f"predictors must have shape ({self._llayout_channels()},), got {x.shape}")
        if st == L.ERR_X_NONFINITE:
            raise ValueError("predictors contain NaN or inf")
        if st == L.ERR_E_NONFINITE:
            raise ValueError("error contains NaN or inf")
        so = self._offs["status"]
        code = int(self.state[so])
        self.state[so] = 0.0
        tick = int(self.state[self._offs["count"]])
        if code >= L.ERR_DIVERGED:
            layer = code - L.ERR_DIVERGED
            raise DivergenceError(f"weight update of layer {layer} at tick {tick} would make "
                                  f"weights non-finite; weights left unchanged", layer, tick)
        raise DivergenceError(f"network output is not finite at tick {tick}", None, tick)

    def _llayout_channels(self) -> int:
        bs, bl, ns, nl = _k.learner_parts(self._lstate, self._llayout)
        return int(bl[L.BANK_NCH])

    def reset(self) -> None:
        """Forget the stored passes and errors (keep h and c)."""
        for name in ("errors", "ring", "e", "count", "status"):
            o = self._offs[name]
            n = int(np.prod(dict(_fields(self.K, int(self.layout[A.ADJ_P]), self._n_out))[name]))
            self.state[o:o + n] = 0.0

"""ClosedLoopLearner: filter bank + network + error filter + output weights, one tick at a time.

Per control tick ``t`` the learner receives the predictors ``p_t`` and the
closed-loop error ``E_t`` (measured by the reflex sensors) and returns the
predictive action ``A_P(t) = c . y_t``.  Timing (``lag``):

* ``lag=1`` (default): ``E_t`` is the consequence of actions up to ``t-1``, so
  the network first learns from ``E_t`` against the activations of the
  previous forward pass, then filters ``p_t`` and runs the forward pass that
  gives ``A_P(t)``.  The first tick only runs the forward pass.
* ``lag=0``: filter ``p_t``, forward (giving ``A_P(t)``), then learn from
  ``E_t`` against that same forward pass (the reference simulator's order).

The error fed to the network is ``e = E`` (the paper's ``T_R = 1``) or, with
an ``error_filter``, ``e = (T_hat_R * E)``: ``E`` filtered causally by an IIR
model of the reflex-loop transfer function.
"""
from __future__ import annotations

import functools
import os
import weakref
from typing import Any

import numpy as np

from . import kernels as _k
from ._checks import F64, as_error, as_float_array, as_int, as_sos, isfinite, pole_magnitudes
from ._io import load_npz, require, save_npz
from .errors import DivergenceError
from .filterbank import FilterBank
from .kernels import layout as L
from .network import Network

__all__ = ["ClosedLoopLearner", "error_filter_sos"]

_ndarray = np.ndarray
_step = _k.learner_step
_step_vec = _k.learner_step_vec


def _plain_step_signature():
    """``learner_step``'s plain signature: ``(C float64 vector, float64 vector of any stride,
    float) -> float``."""
    from numba import types

    return types.float64(types.Array(types.float64, 1, "C"), types.Array(types.float64, 1, "A"),
                         types.float64)


@functools.lru_cache(maxsize=None)
def _entry_step():
    """What ``step`` calls with ``(packed buffer, x, float)``: a callable that raises
    ``TypeError`` unless ``x`` is a 1-D float64 vector (any stride). Built on first use;
    with numba's cache that is a load.

    With the ``unbox`` intrinsics (``kernels._unbox``): the compiled entry point of
    ``learner_step_borrowed``, past numba's dispatcher (``kernels._jit.entry``), whose wrapper
    checks ``x`` and unboxes both arrays without a MemInfo; the caller must check that ``x``
    is an ``ndarray``. Without them: ``learner_step`` compiled for exactly the plain types
    (``kernels._jit.exact``), whose dispatcher does the type check."""
    from numba import types

    from .kernels import _unbox
    from .kernels._jit import entry, exact

    if _unbox.UNBOX:
        return entry(_k.learner_step_borrowed,
                     types.float64(_unbox.BORROWED_C, _unbox.CHECKED_A, types.float64))
    return exact(_step, _plain_step_signature())


def error_filter_sos(error_filter: Any) -> np.ndarray:
    """Normalise an error filter to a ``(n_sections, 6)`` SOS array.

    Accepts a ``(b, a)`` pair of 1-D coefficient arrays (``a[0] != 0``), an
    SOS array in scipy's layout, or an object with an ``sos`` attribute.
    The filter must be causal and stable (every pole inside the unit circle).
    """
    from scipy import signal  # scipy.signal is only needed at construction

    if hasattr(error_filter, "sos") and not isinstance(error_filter, np.ndarray):
        error_filter = error_filter.sos
    if isinstance(error_filter, tuple) and len(error_filter) == 2:
        b = as_float_array(error_filter[0], "error_filter b", ndim=1)
        a = as_float_array(error_filter[1], "error_filter a", ndim=1)
        if b.size == 0 or a.size == 0 or a[0] == 0.0:
            raise ValueError("error_filter: b and a must be non-empty with a[0] != 0")
        b, a = b / a[0], a / a[0]
        nz = np.flatnonzero(b)
        if nz.size == 0:
            raise ValueError("error_filter: b must not be all zeros")
        delay = int(nz[0])  # leading zeros of b are a pure delay z^-delay
        b = b[delay:]
        n = max(len(b), len(a))
        # Equal lengths keep tf2sos from reading trailing zeros as anything else.
        b = np.concatenate([b, np.zeros(n - len(b))])
        a = np.concatenate([a, np.zeros(n - len(a))])
        sections = [np.array([[b[0], 0.0, 0.0, 1.0, 0.0, 0.0]])] if n == 1 else [signal.tf2sos(b, a)]
        # tf2sos cannot hold a delay, so it gets sections of its own.
        sections += [np.array([[0.0, 0.0, 1.0, 1.0, 0.0, 0.0]])] * (delay // 2)
        if delay % 2:
            sections.append(np.array([[0.0, 1.0, 0.0, 1.0, 0.0, 0.0]]))
        sos = np.vstack(sections)
    else:
        sos = as_sos(error_filter, "error_filter")
    sos = np.ascontiguousarray(sos, dtype=F64)
    # Strictly inside: a marginal error filter would let E's history grow without bound.
    mag = float(np.max(pole_magnitudes(sos)))
    if mag >= 1.0:
        raise ValueError(f"error_filter is not stable (pole magnitude {mag:.6g})")
    return sos


def _owned(obj: Any, name: str) -> None:
    owner = obj._owner() if obj._owner is not None else None
    if owner is not None:
        raise ValueError(f"{name} already belongs to another ClosedLoopLearner")


class ClosedLoopLearner:
    """Closed-loop deep learning from the reflex error, one control tick at a time.

    Parameters
    ----------
    filterbank : FilterBank
        Turns the ``m`` predictors into ``filterbank.n_outputs`` network inputs.
    network : Network
        ``network.n_inputs`` must equal ``filterbank.n_outputs``.
    output_weights : array_like or None
        ``c`` in ``A_P = c . y`` (length ``network.n_outputs``); None means all ones.
    error_filter : (b, a), SOS array, object with ``.sos``, or None
        Causal IIR model of ``T_R`` applied to ``E`` before propagation
        (per error channel, with its own state); None means ``e = E``.
        Not the gradient: filtering E adds the loop's phase lag (see
        ``rtcldl.zspace.errorfilter``); ``loop_response`` follows the gradient.
    lag : {1, 0}
        Timing of learning relative to the forward pass (see the module docstring).
    loop_response : (K,) array_like or None
        ``h[k] = dE_t/dA_P(t-k)``: with it the learner follows the true gradient
        of ``1/2 sum E_t^2`` through the reflex loop (the delayed adjoint, see
        ``rtcldl._adjoint``; ``rtcldl.zspace.loop_response`` gives ``h`` from a
        loop model).  Not combined with ``error_filter``; the error must be a scalar.
    adjoint : {"incremental", "delayed"}
        With ``loop_response``: up to ``K`` back-propagations per tick and no
        added delay ("incremental", the default), or one per tick applied
        ``K-1`` ticks late ("delayed"; needs a smaller learning rate).

    Notes
    -----
    The learner takes over the bank's and the network's state: from now on
    they are views into the learner's arrays, so ``network.weights`` shows
    what the learner learnt.  A bank or network belongs to one learner at a time.
    """

    def __init__(self, filterbank: FilterBank, network: Network, output_weights: Any = None,
                 error_filter: Any = None, lag: int = 1, loop_response: Any = None,
                 adjoint: str = "incremental"):
        if not isinstance(filterbank, FilterBank):
            raise TypeError(f"filterbank must be a FilterBank, got {type(filterbank).__name__}")
        if not isinstance(network, Network):
            raise TypeError(f"network must be a Network, got {type(network).__name__}")
        if network.n_inputs != filterbank.n_outputs:
            raise ValueError(f"network.n_inputs ({network.n_inputs}) must equal "
                             f"filterbank.n_outputs ({filterbank.n_outputs})")
        n_out = network.n_outputs
        c = (np.ones(n_out) if output_weights is None else
             as_float_array(output_weights, "output_weights", shape=(n_out,)))
        sos = None if error_filter is None else error_filter_sos(error_filter)
        lag = as_int(lag, "lag")
        if lag not in (0, 1):
            raise ValueError(f"lag must be 0 or 1, got {lag}")
        if loop_response is not None:
            if error_filter is not None:
                raise ValueError("give error_filter or loop_response, not both")
            from ._adjoint import check_loop_response, check_mode
            loop_response, adjoint = check_loop_response(loop_response, lag), check_mode(adjoint)
        _owned(filterbank, "filterbank")
        _owned(network, "network")

        bank_state, bank_layout = filterbank.kernel_args
        net_state, net_layout = network.kernel_args
        ints = {"n_outputs": n_out, "n_sections": 0 if sos is None else sos.shape[0], "lag": lag,
                "bank_size": bank_state.size, "net_size": net_state.size,
                "bank_layout": L.LRN_HDR, "bank_layout_len": bank_layout.size,
                "net_layout": L.LRN_HDR + bank_layout.size, "net_layout_len": net_layout.size}
        header, size = L.LEARNER.build(ints, 0)
        # one buffer [n | layout | state]: a step from Python unboxes one array fewer
        packed, layout, state = L.pack_learner(np.concatenate([header, bank_layout, net_layout]), size)
        views = L.LEARNER.views(header, state)
        views["bank"][:] = bank_state
        views["net"][:] = net_state
        views["c"][:] = c
        if sos is not None:
            views["ef_coef"][:] = sos
        views["scalars"][L.LS_LEARNING] = 1.0

        self._state, self._layout, self._packed = state, layout, packed
        # the fast step (a numba cache load, ~0.3 s, once per process); the adjoint mode has its own
        self._entry = _entry_step() if loop_response is None else None
        self._c, self._ef_state, self._scalars = views["c"], views["ef_state"], views["scalars"]
        self._sos = sos
        self._lag = lag
        self._bank, self._net = filterbank, network
        filterbank._bind(views["bank"])
        network._bind(views["net"])
        filterbank._owner = weakref.ref(self)
        network._owner = weakref.ref(self)
        self._adjoint = None
        if loop_response is not None:  # gradient-following mode: step/run go to its kernel
            from ._adjoint import AdjointState
            off_scalars = int(header[L.LEARNER.slot("scalars")])
            self._adjoint = adj = AdjointState(state, layout, network, c, loop_response, lag,
                                               off_scalars + L.LS_LEARNING, off_scalars + L.LS_TICKS, adjoint)
            self.step = adj.step
            self.run = functools.partial(adj.run, n_channels=filterbank.n_channels)

    # -- the tick ----------------------------------------------------------------
    def step(self, predictors: Any, error: Any) -> float:
        """One control tick: learn from ``error`` (E_t) and return ``A_P(t)``.

        Parameters
        ----------
        predictors : (m,) array_like
            ``p_t``, one value per filter-bank channel.
        error : float or (n_out,) array_like
            The closed-loop error ``E_t``; a scalar is broadcast to every output.

        Raises
        ------
        ValueError, TypeError
            Bad shape, dtype or a non-finite value; no state has changed.
        DivergenceError
            The update would make a weight non-finite; it was not applied.
        """
        # Fast path: a float (also numpy.float64) and an ndarray go straight to the compiled
        # kernel (_entry_step), which refuses with TypeError an x that is not a 1-D float64
        # vector; these two tests must stay (the entry point reads x as an ndarray struct).
        # Anything else is converted and checked by _step_other.  The kernel checks the values.
        if (error.__class__ is float or isinstance(error, float)) and predictors.__class__ is _ndarray:
            try:
                a = self._entry(self._packed, predictors, error)
            except TypeError:  # another dtype or number of dimensions: nothing has run
                return self._step_other(predictors, error)
            if a - a != 0.0:  # NaN (refused or diverged) or inf; cheaper than isfinite
                self._raise_tick(predictors, error)
            return a
        return self._step_other(predictors, error)

    def _step_other(self, x: Any, error: Any) -> float:
        """``step`` for inputs off the fast path: convert, then let numba dispatch."""
        if x.__class__ is not _ndarray or x.dtype is not F64 or x.ndim != 1:
            x = as_float_array(x, "predictors", ndim=1, finite=False)
        if isinstance(error, float):
            a = _step(self._packed, x, error)
        else:
            a = _step_vec(self._packed, x, self._error_array(error))
        if not isfinite(a):
            self._raise_tick(x, error)
        return float(a)  # interpreted (NUMBA_DISABLE_JIT=1) the kernel gives a numpy.float64

    def _error_array(self, error: Any) -> np.ndarray:
        return as_error(error, self.network.n_outputs, finite=False)

    def _raise_tick(self, x: np.ndarray, error: Any) -> None:
        e = self._error_array(error)
        st = _k.learner_check(self._state, self._layout, x, e)
        m = self.filterbank.n_channels
        if st == L.ERR_X_SHAPE:
            raise ValueError(f"predictors must have shape ({m},), got {x.shape}")
        if st == L.ERR_X_NONFINITE:
            raise ValueError("predictors contain NaN or inf")
        if st == L.ERR_E_SHAPE:
            raise ValueError(f"error must be a scalar or have shape ({self.network.n_outputs},), "
                             f"got {np.shape(error)}")
        if st == L.ERR_E_NONFINITE:
            raise ValueError("error contains NaN or inf")
        code = _k.learner_status(self._state, self._layout)
        _k.learner_clear_status(self._state, self._layout)
        tick = self.ticks
        if code >= L.ERR_DIVERGED:
            layer = code - L.ERR_DIVERGED
            raise DivergenceError(f"weight update of layer {layer} at tick {tick} would make "
                                  f"weights non-finite; weights left unchanged", layer, tick)
        raise DivergenceError(f"network output is not finite at tick {tick}", None, tick)

    def run(self, predictors: Any, errors: Any) -> np.ndarray:
        """Run ``T`` ticks inside one kernel call; return the ``(T,)`` actions.

        ``predictors`` is ``(T, m)``; ``errors`` is ``(T,)`` (scalar per tick)
        or ``(T, n_out)``.  Equivalent to calling ``step`` T times.
        """
        P = as_float_array(predictors, "predictors", shape=(None, self.filterbank.n_channels))
        E = as_float_array(errors, "errors")
        if E.ndim == 1:
            E = E.reshape(-1, 1)
        if E.ndim != 2 or E.shape[0] != P.shape[0] or E.shape[1] not in (1, self.network.n_outputs):
            raise ValueError(f"errors must have shape ({P.shape[0]},) or "
                             f"({P.shape[0]}, {self.network.n_outputs}), got {np.shape(errors)}")
        out = np.empty(P.shape[0])
        done = _k.learner_run(self._state, self._layout, P, E, out)
        if done < P.shape[0]:
            try:
                self._raise_tick(P[done], E[done])
            except DivergenceError as exc:
                exc.actions = out[:done].copy()
                raise
        return out

    # -- state --------------------------------------------------------------------
    @property
    def learning(self) -> bool:
        """False freezes the weights (the forward pass still runs)."""
        return bool(self._scalars[L.LS_LEARNING] != 0.0)

    @learning.setter
    def learning(self, value: bool) -> None:
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f"learning must be a bool, got {type(value).__name__}")
        self._scalars[L.LS_LEARNING] = 1.0 if value else 0.0

    @property
    def ticks(self) -> int:
        """Ticks completed since construction or the last ``reset``."""
        return int(self._scalars[L.LS_TICKS])

    @property
    def lag(self) -> int:
        return self._lag

    @property
    def filterbank(self) -> FilterBank:
        return self._bank

    @property
    def network(self) -> Network:
        return self._net

    @property
    def output_weights(self) -> np.ndarray:
        """``c`` (a copy)."""
        return self._c.copy()

    @property
    def error_filter(self) -> np.ndarray | None:
        """The error filter's SOS (a copy), or None."""
        return None if self._sos is None else self._sos.copy()

    @property
    def kernel_args(self) -> tuple[np.ndarray, np.ndarray]:
        """``(state, layout)`` for ``rtcldl.kernels.learner_tick`` / ``learner_run``."""
        return self._state, self._layout

    def reset(self) -> None:
        """Clear filter-bank and error-filter state and the last forward pass; keep weights."""
        self._bank.reset()
        self._net.reset()
        self._ef_state[:] = 0.0
        self._scalars[L.LS_TICKS] = 0.0
        self._scalars[L.LS_STATUS] = 0.0
        self._scalars[L.LS_ERROR_SLOT] = 0.0
        if self._adjoint is not None:
            self._adjoint.reset()

    # -- persistence --------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write the whole learner (configuration and state) to a versioned ``.npz``, atomically."""
        config = {"filterbank": self._bank._to_config(), "network": self._net._config,
                  "output_weights": self._c.tolist(), "lag": self._lag,
                  "error_filter": None if self._sos is None else self._sos.tolist(),
                  "loop_response": None if self._adjoint is None else self._adjoint.h.tolist(),
                  "adjoint": None if self._adjoint is None else self._adjoint.mode}
        arrays = {"learner_state": self._state.copy()}
        if self._adjoint is not None:
            arrays["adjoint_state"] = self._adjoint.state.copy()
        arrays.update(self._net._to_arrays("net_"))
        save_npz(path, "ClosedLoopLearner", config, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ClosedLoopLearner":
        """Read a file written by ``save``; the learner continues bit for bit."""
        config, arrays = load_npz(path, "ClosedLoopLearner")
        try:
            bank = FilterBank._from_config(config["filterbank"])
            net = Network._from_config(config["network"], path)
            ef = config["error_filter"]
            learner = cls(bank, net, config["output_weights"],
                          None if ef is None else np.array(ef), config["lag"],
                          loop_response=config.get("loop_response"), adjoint=config.get("adjoint") or "incremental")
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{path}: invalid learner configuration: {exc}") from None
        state = require(arrays, "learner_state", learner._state.shape, path)
        net._load_arrays(arrays, "net_", path)  # W_init (state is overwritten next)
        learner._state[:] = state
        if learner._adjoint is not None:
            learner._adjoint.state[:] = require(arrays, "adjoint_state", learner._adjoint.state.shape, path)
        return learner

    def __repr__(self) -> str:
        return (f"ClosedLoopLearner({self._bank!r}, {self._net!r}, lag={self._lag}, "
                f"error_filter={'yes' if self._sos is not None else 'no'})")

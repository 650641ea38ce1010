"""The linear test loop, simulated tick by tick in the time domain.

This is deliberately independent of python-control: ``Q_R`` is written down
by hand as a difference equation, so that comparing this simulation with the
z-space formulas of ``rtcldl.zspace`` tests the formulas, not python-control
against itself.

Per tick ``t`` (all zero before ``t = 0``)::

    S_a[t] = sum_{k>=1} b_k x[t-k] - sum_{k>=1} a_k S_a[t-k]    (Q_R, strictly proper)
    E[t]   = S_d[t] - S_a[t]
    A_R[t] = H_R * E[t]                                         (P reflex)
    A_P[t] = controller(p[t], E[t]) + extra[t]                  (e.g. ClosedLoopLearner.step)
    x[t]   = D[t - T] + A_R[t] + A_P[t]

The disturbance reaches the predictor at once (``p[t] = D[t]``) and the
reflex ``T`` ticks later.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

import rtcldl

FAMILIES = ("delay", "integrator")


@dataclass(frozen=True)
class LoopSpec:
    """One linear test loop.

    Parameters
    ----------
    family : {"delay", "integrator"}
        ``Q_R = k z^-d`` (pure delay) or ``Q_R = k z^-d / (1 - z^-1)``
        (accumulator with a delay).
    delay : int
        ``d >= 1`` ticks of delay in ``Q_R``.
    gain : float
        The reflex's P gain ``H_R``.
    T : int
        Delay of the disturbance at the reflex input (ticks).
    k : float
        Gain of ``Q_R``.
    """

    family: str
    delay: int
    gain: float
    T: int = 3
    k: float = 1.0

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"family must be one of {FAMILIES}, got {self.family!r}")
        if self.delay < 1:
            raise ValueError("delay must be >= 1 (the loop must be strictly proper)")

    @property
    def label(self) -> str:
        q = f"z^-{self.delay}" if self.family == "delay" else f"z^-{self.delay}/(1-z^-1)"
        if self.k != 1.0:
            q = f"{self.k:g}*{q}"
        return f"Q_R={q}, H_R={self.gain:g}, T={self.T}"

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """``(b, a)`` of ``Q_R`` in powers of ``z^-1``, written down by hand."""
        b = np.zeros(self.delay + 1)
        b[self.delay] = self.k
        a = np.array([1.0]) if self.family == "delay" else np.array([1.0, -1.0])
        return b, a

    def zspace(self):
        """The same loop as an ``rtcldl.zspace.ReflexLoop`` (python-control)."""
        from rtcldl.zspace import ReflexLoop, delay, integrator

        q = delay(self.delay, gain=self.k) if self.family == "delay" else integrator(self.delay, gain=self.k)
        return ReflexLoop(q, self.gain, T=self.T)


@dataclass(frozen=True)
class LoopRun:
    """Recorded signals of one run (one value per tick)."""

    e: np.ndarray
    a_p: np.ndarray
    a_r: np.ndarray
    s_a: np.ndarray
    x: np.ndarray
    d: np.ndarray
    s_d: np.ndarray


def desired_action(spec: LoopSpec, d: np.ndarray) -> np.ndarray:
    """``A_P^d[t] = -D[t - T]``: with ``S_d = 0`` it makes ``Q_R (D z^-T + A_P^d) = 0``."""
    out = np.zeros_like(d)
    out[spec.T:] = -d[: d.size - spec.T]
    return out


def disturbance(n: int, seed: int = 0, pole: float = 0.7) -> np.ndarray:
    """A smooth random disturbance with unit RMS: Gaussian noise through a
    double real pole at ``pole`` (seeded, reproducible)."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    w = rng.standard_normal(n + 200)
    y = lfilter([1.0], np.polymul([1.0, -pole], [1.0, -pole]), w)[200:]  # drop the start-up
    return np.ascontiguousarray(y / np.sqrt(np.mean(y ** 2)))


Controller = Callable[[np.ndarray, float], float]


def run_loop(spec: LoopSpec, d: np.ndarray, controller: Optional[Controller] = None,
             a_p: Optional[np.ndarray] = None, extra: Optional[np.ndarray] = None,
             s_d: Optional[np.ndarray] = None) -> LoopRun:
    """Simulate the loop for ``len(d)`` ticks.

    Parameters
    ----------
    spec : LoopSpec
    d : (n,) array
        Disturbance; the predictor is ``p[t] = [d[t]]``.
    controller : callable, optional
        ``controller(p_t, E_t) -> A_P(t)`` called once per tick, e.g.
        ``ClosedLoopLearner.step``.
    a_p : (n,) array, optional
        A fixed predictive action instead of a controller.
    extra : (n,) array, optional
        Added to ``A_P`` where it enters the loop (a perturbation the
        controller does not see).
    s_d : (n,) array, optional
        Desired state (default 0).
    """
    d = np.ascontiguousarray(d, dtype=float)
    n = d.size
    b, a = spec.coefficients()
    s_d = np.zeros(n) if s_d is None else np.ascontiguousarray(s_d, dtype=float)
    extra = np.zeros(n) if extra is None else np.ascontiguousarray(extra, dtype=float)
    if controller is not None and a_p is not None:
        raise ValueError("give controller or a_p, not both")
    fixed = None if a_p is None else np.ascontiguousarray(a_p, dtype=float)
    nb, na = b.size, a.size
    # Zero-padded histories so that index t-k never goes below 0.
    pad = max(nb, na)
    x = np.zeros(n + pad)
    s = np.zeros(n + pad)
    e = np.zeros(n)
    ap = np.zeros(n)
    ar = np.zeros(n)
    p = np.zeros(1)
    for t in range(n):
        i = t + pad
        acc = 0.0
        for k in range(1, nb):
            acc += b[k] * x[i - k]
        for k in range(1, na):
            acc -= a[k] * s[i - k]
        s[i] = acc
        e[t] = s_d[t] - acc
        ar[t] = spec.gain * e[t]
        if controller is not None:
            p[0] = d[t]
            ap[t] = controller(p, float(e[t]))
        elif fixed is not None:
            ap[t] = fixed[t]
        ap[t] += extra[t]
        x[i] = (d[t - spec.T] if t >= spec.T else 0.0) + ar[t] + ap[t]
    return LoopRun(e=e, a_p=ap, a_r=ar, s_a=s[pad:].copy(), x=x[pad:].copy(), d=d, s_d=s_d)


def fixed_action_error(spec: LoopSpec, d: np.ndarray, a_p: np.ndarray) -> np.ndarray:
    """E of :func:`run_loop` with a fixed ``a_p`` (S_d = 0), by ``scipy.signal.lfilter`` on the same
    hand-written difference equation: ``S = Q_R (D z^-T + H_R E + A_P)``, ``E = -S`` gives
    ``(a + H_R b) S = b (D z^-T + A_P)`` (a vectorised twin; ``tests`` compare the two)."""
    from scipy.signal import lfilter

    b, a = spec.coefficients()
    n = max(a.size, b.size)
    bp, ap = np.r_[b, np.zeros(n - b.size)], np.r_[a, np.zeros(n - a.size)]
    x = np.asarray(a_p, dtype=float).copy()
    x[spec.T:] += d[: d.size - spec.T]
    return -lfilter(bp, ap + spec.gain * bp, x)


def deadbeat_action(spec: LoopSpec, d: np.ndarray) -> np.ndarray:
    """A causal ``A_P`` that forces ``E[t] = 0`` for every ``t``, found by
    solving the time-domain recursion tick by tick (not from ``A_P^d``).

    ``S_a[t+d]`` depends on ``x`` only up to ``x[t]``, with slope ``b_d``; so
    ``x[t]`` is chosen to make ``S_a[t+d] = S_d = 0``.
    """
    b, a = spec.coefficients()
    n = d.size
    lead = spec.delay
    pad = max(b.size, a.size) + lead
    x = np.zeros(n + pad)
    s = np.zeros(n + pad)

    def s_at(xh: np.ndarray, sh: np.ndarray, i: int) -> float:
        acc = 0.0
        for k in range(1, b.size):
            acc += b[k] * xh[i - k]
        for k in range(1, a.size):
            acc -= a[k] * sh[i - k]
        return acc

    ap = np.zeros(n)
    for t in range(n):
        i = t + pad
        s[i] = s_at(x, s, i)
        e_t = -s[i]
        # Predict S_a[t+lead] with x[t] = 0 (x after t does not enter).
        xh, sh = x.copy(), s.copy()
        xh[i] = 0.0
        for j in range(1, lead + 1):
            if i + j < xh.size:
                sh[i + j] = s_at(xh, sh, i + j)
        s0 = sh[i + lead] if i + lead < sh.size else 0.0
        x_t = -s0 / b[lead]
        ap[t] = x_t - (d[t - spec.T] if t >= spec.T else 0.0) - spec.gain * e_t
        x[i] = x_t
    return ap


def make_learner(n_filters: int = 5, layer_sizes=(1,), activation: str = "linear", learning_rate: float = 0.0,
                 seed: int = 0, init: str = "uniform_symmetric", bank: str = "resonator",
                 error_filter=None, lag: int = 1, init_scale=None, loop_response=None, adjoint="incremental"):
    """A ``ClosedLoopLearner`` for the one-predictor test loop (public API only).

    ``bank="resonator"`` is the paper's bank (periods 3..10 ticks, Q = 0.51);
    ``bank="delay"`` is a delay line with taps ``0..n_filters-1``.
    """
    fb = make_bank(n_filters, bank)
    net = rtcldl.Network(n_inputs=fb.n_outputs, layer_sizes=list(layer_sizes), activation=activation,
                         learning_rate=learning_rate, seed=seed, init=init, bias=False, init_scale=init_scale)
    if loop_response is not None:  # only passed when used: the keyword is the gradient learner's
        return rtcldl.ClosedLoopLearner(fb, net, lag=lag, loop_response=loop_response, adjoint=adjoint)
    return rtcldl.ClosedLoopLearner(fb, net, error_filter=error_filter, lag=lag)


def make_bank(n_filters: int = 5, bank: str = "resonator"):
    """The filter bank of :func:`make_learner` (one channel)."""
    if bank == "resonator":
        return rtcldl.FilterBank(n_channels=1, n_filters=n_filters, min_period=3, max_period=10, q=0.51)
    if bank == "delay":
        return rtcldl.FilterBank.delay_line(1, n_filters)
    raise ValueError(f"bank must be 'resonator' or 'delay', got {bank!r}")


def forced(sys, u: np.ndarray) -> np.ndarray:
    """``sys * u`` by python-control's ``forced_response`` (zero initial state)."""
    import control

    t = np.arange(u.size) * float(sys.dt)
    return np.asarray(control.forced_response(sys, t, u).outputs, dtype=float).reshape(-1)

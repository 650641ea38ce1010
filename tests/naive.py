"""Plain-NumPy twins of rtcldl's kernels, written from DESIGN.md §1-3 (not from the kernels).

Every ``naive_*`` function here is the slow, obvious version of one kernel in
``rtcldl.kernels``; the kernel tests run both side by side.  The twins work on
ordinary Python objects (lists of 2-D arrays, a small ``NaiveNet`` record)
instead of the flat ``(state, layout)`` arrays, so they share no code and no
offset arithmetic with the library.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

ACT_NAMES = ("tanh", "sigmoid_centered", "linear", "relu")
CODE_OF = {"tanh": 0, "sigmoid_centered": 1, "linear": 2, "relu": 3}


# --- filter bank -------------------------------------------------------------
def naive_lowpass_coeffs(f: float, q: float) -> tuple[float, float, float]:
    """``(a1, a2, b0)`` of DESIGN §3's impulse-invariant resonator lowpass."""
    w = 2 * np.pi * f
    sigma = w / (2 * q)
    wd = np.sqrt(w ** 2 - sigma ** 2)
    a1 = -2 * np.exp(-sigma) * np.cos(wd)
    a2 = np.exp(-2 * sigma)
    return a1, a2, 1 + a1 + a2


def naive_bank_frequencies(k: int, tmin: float, tmax: float) -> np.ndarray:
    if k == 1:
        return np.array([1.0 / tmax])
    return np.linspace(1.0 / tmax, 1.0 / tmin, k)


def naive_sos_bank_step(sos, zi, x):
    """K parallel biquads per channel, transposed direct form II; returns ``(out, new_zi)``.

    ``zi`` has shape ``(m, K, 2)``; output is channel-major ``(m*K,)``.
    """
    m, K = len(x), sos.shape[0]
    out = np.empty(m * K)
    z = zi.copy()
    for c in range(m):
        for k in range(K):
            b0, b1, b2, _a0, a1, a2 = sos[k]
            y = b0 * x[c] + z[c, k, 0]
            z0 = b1 * x[c] - a1 * y + z[c, k, 1]
            z1 = b2 * x[c] - a2 * y
            z[c, k] = (z0, z1)
            out[c * K + k] = y
    return out, z


def naive_delay_bank_step(taps, x):
    """K-tap delay line per channel: ``out[c*K + k] = x_c[t-k]``; ``taps`` is the previous out."""
    m = len(x)
    K = len(taps) // m
    t = taps.reshape(m, K)
    out = np.concatenate([np.asarray(x, float)[:, None], t[:, :-1]], axis=1)
    return out.ravel()


class NaiveBank:
    """A filter bank (``kind`` "iir" with an SOS, or "delay") as ordinary arrays."""

    def __init__(self, kind, n_channels, sos=None, n_taps=None):
        self.kind = kind
        self.m = n_channels
        self.sos = None if sos is None else np.array(sos, float)
        self.K = self.sos.shape[0] if kind == "iir" else n_taps
        self.zi = np.zeros((self.m, self.K, 2))
        self.out = np.zeros(self.m * self.K)

    def step(self, x):
        if self.kind == "iir":
            self.out, self.zi = naive_sos_bank_step(self.sos, self.zi, x)
        else:
            self.out = naive_delay_bank_step(self.out, x)
        return self.out.copy()


def naive_bank_run(bank: NaiveBank, X):
    return np.array([bank.step(x) for x in X])


# --- activations ----------------------------------------------------------------
def naive_activate(name, s):
    s = np.asarray(s, float)
    if name == "tanh":
        return np.tanh(s)
    if name == "sigmoid_centered":
        with np.errstate(over="ignore"):
            return 1.0 / (1.0 + np.exp(-s)) - 0.5
    if name == "linear":
        return s.copy()
    if name == "relu":
        return np.where(s > 0, s, 0.0)
    raise ValueError(name)


def naive_activate_derivative(name, s):
    """``f'(s)`` computed from ``s`` alone (the kernel may use ``y``)."""
    s = np.asarray(s, float)
    if name == "tanh":
        return 1.0 - np.tanh(s) ** 2
    if name == "sigmoid_centered":
        y = naive_activate(name, s)
        return (0.5 + y) * (0.5 - y)
    if name == "linear":
        return np.ones_like(s)
    if name == "relu":
        return (s > 0).astype(float)
    raise ValueError(name)


# --- dense primitives -------------------------------------------------------------
def naive_dense_forward(W, b, use_bias, gain, act, x):
    """Returns ``(s, y)`` with ``s = gain * W x + b``."""
    s = gain * (np.asarray(W) @ np.asarray(x))
    if use_bias:
        s = s + b
    return s, naive_activate(act, s)


def naive_output_deltas(e, act, s):
    e = np.asarray(e, float)
    e = np.full(len(s), e[0]) if e.size == 1 else e
    return e * naive_activate_derivative(act, s)


def naive_backprop_deltas(W_next, d_next, act, s):
    return naive_activate_derivative(act, s) * (np.asarray(W_next).T @ d_next)


def naive_local_deltas(W_next, e_global, act, s):
    return naive_activate_derivative(act, s) * e_global * np.asarray(W_next).sum(axis=0)


def naive_dense_update(W, x, d, eta):
    return W + eta * np.outer(d, x)


def naive_bias_update(b, d, eta_b):
    return b + eta_b * d


# --- whole network ------------------------------------------------------------------
@dataclass
class NaiveNet:
    W: list
    b: list
    acts: list
    gains: list
    etas: list
    eta_b: float
    bias: bool
    prop: str
    s: list = field(default_factory=list)
    y: list = field(default_factory=list)
    x: list = field(default_factory=list)  # input each layer saw
    d: list = field(default_factory=list)
    updates: int = 0

    @classmethod
    def from_network(cls, net) -> "NaiveNet":
        cfg = net._config
        return cls(W=net.weights, b=net.biases, acts=list(net.activations),
                   gains=list(cfg["input_gains"]), etas=list(net.learning_rate),
                   eta_b=float(cfg["bias_learning_rate"]) if cfg["bias"] else 0.0,
                   bias=bool(cfg["bias"]), prop=net.propagation)

    def copy(self) -> "NaiveNet":
        return NaiveNet([w.copy() for w in self.W], [b.copy() for b in self.b], list(self.acts),
                        list(self.gains), list(self.etas), self.eta_b, self.bias, self.prop,
                        [a.copy() for a in self.s], [a.copy() for a in self.y],
                        [a.copy() for a in self.x], [a.copy() for a in self.d], self.updates)


def naive_network_forward(net: NaiveNet, u):
    """DESIGN §2 forward pass; stores s, y and each layer's input; returns y."""
    x = np.array(u, float)
    net.s, net.y, net.x = [], [], []
    for W, b, act, g in zip(net.W, net.b, net.acts, net.gains):
        s, y = naive_dense_forward(W, b, net.bias, g, act, x)
        net.x.append(x)
        net.s.append(s)
        net.y.append(y)
        x = y
    return net.y[-1].copy()


def naive_network_propagate(net: NaiveNet, e):
    """The deltas of every layer (list, layer order) from error ``e`` (length 1 or n_out)."""
    nl = len(net.W)
    e = np.asarray(e, float).ravel()
    n_out = net.W[-1].shape[0]
    e_full = np.full(n_out, e[0]) if e.size == 1 else e
    e_bar = float(np.mean(e_full))
    d = [None] * nl
    d[-1] = naive_output_deltas(e_full, net.acts[-1], net.s[-1])
    for l in range(nl - 2, -1, -1):
        if net.prop == "backprop":
            d[l] = naive_backprop_deltas(net.W[l + 1], d[l + 1], net.acts[l], net.s[l])
        else:
            d[l] = naive_local_deltas(net.W[l + 1], e_bar, net.acts[l], net.s[l])
    return d


def naive_network_learn(net: NaiveNet, e):
    """Propagate then update every layer (all deltas use the pre-update weights)."""
    net.d = naive_network_propagate(net, e)
    for l in range(len(net.W)):
        net.W[l] = naive_dense_update(net.W[l], net.x[l], net.d[l], net.etas[l])
        if net.bias and net.eta_b != 0.0:
            net.b[l] = naive_bias_update(net.b[l], net.d[l], net.eta_b)
    net.updates += 1


def naive_network_run(net: NaiveNet, U, E):
    """Batch twin of ``network_run``: learn from E[t] (after the first pass), forward U[t]."""
    Y = []
    have_forward = bool(net.s)
    for u, e in zip(U, E):
        if have_forward:
            naive_network_learn(net, e)
        Y.append(naive_network_forward(net, u))
        have_forward = True
    return np.array(Y)


# --- error filter --------------------------------------------------------------------
def naive_sos_filter_step(sos, z, x):
    """One sample through a biquad cascade (scipy's sosfilt recursion); returns ``(y, new_z)``."""
    z = np.array(z, float).copy()
    for k in range(sos.shape[0]):
        b0, b1, b2, _a0, a1, a2 = sos[k]
        y = b0 * x + z[k, 0]
        z0 = b1 * x - a1 * y + z[k, 1]
        z1 = b2 * x - a2 * y
        z[k] = (z0, z1)
        x = y
    return x, z


# --- the fused learner tick ----------------------------------------------------------------
class NaiveLearner:
    """Twin of ``learner_tick``/``learner_tick_vec``/``learner_run`` (DESIGN §2 timing)."""

    def __init__(self, bank: NaiveBank, net: NaiveNet, c, error_sos=None, lag=1):
        self.bank, self.net = bank, net
        self.c = np.asarray(c, float)
        self.sos = None if error_sos is None else np.asarray(error_sos, float)
        self.lag = lag
        n_out = net.W[-1].shape[0]
        nsec = 0 if self.sos is None else self.sos.shape[0]
        self.ez = np.zeros((n_out, nsec, 2))
        self.have_forward = False
        self.learning = True
        self.ticks = 0

    def _learn(self, E):
        E = np.asarray(E, float).ravel()
        if self.sos is not None:
            e = np.empty(E.size)
            for k in range(E.size):
                e[k], self.ez[k] = naive_sos_filter_step(self.sos, self.ez[k], E[k])
        else:
            e = E.copy()
        if self.learning and self.have_forward:
            naive_network_learn(self.net, e)

    def tick(self, p, E):
        if self.lag == 1:
            self._learn(E)
        u = self.bank.step(p)
        y = naive_network_forward(self.net, u)
        self.have_forward = True
        a = float(self.c @ y)
        if self.lag == 0:
            self._learn(E)
        self.ticks += 1
        return a

    def run(self, P, E):
        E = np.asarray(E, float)
        if E.ndim == 1:
            E = E[:, None]
        return np.array([self.tick(p, e) for p, e in zip(P, E)])


def naive_learner_from(learner) -> NaiveLearner:
    """A NaiveLearner with the configuration and current weights of a (fresh) ClosedLoopLearner."""
    fb = learner.filterbank
    if fb.kind == "iir":
        bank = NaiveBank("iir", fb.n_channels, sos=fb.sos)
    else:
        bank = NaiveBank("delay", fb.n_channels, n_taps=fb.n_filters)
    nv = NaiveLearner(bank, NaiveNet.from_network(learner.network), learner.output_weights,
                      learner.error_filter, learner.lag)
    return nv


def impulse_duration_above(sos_row, frac=0.01, n=400):
    """Number of samples from the first to the last sample where |h| >= frac * max|h|."""
    b0, _, _, _, a1, a2 = sos_row
    h = np.zeros(n)
    y1 = y2 = 0.0
    for t in range(n):
        x = 1.0 if t == 0 else 0.0
        y = b0 * x - a1 * y1 - a2 * y2
        h[t] = y
        y2, y1 = y1, y
    above = np.flatnonzero(np.abs(h) >= frac * np.max(np.abs(h)))
    return int(above[-1] - above[0] + 1), h


def ulp_diff(a, b):
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    return np.max(np.abs(a - b) / np.spacing(np.maximum(np.abs(a), np.abs(b)) + 1e-300))


# --- helpers shared by the test modules (not twins) ------------------------------------
def snapshot(*arrays):
    """Copies of arrays (or of an object's kernel_args state) to compare after a call."""
    return [np.array(a, copy=True) for a in arrays]


def assert_same(before, after):
    assert len(before) == len(after)
    for b, a in zip(before, after):
        np.testing.assert_array_equal(b, a)
        assert b.dtype == a.dtype and b.tobytes() == a.tobytes()  # bit for bit (-0.0, NaN payloads)


def max_abs(a, b):
    return float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float))))

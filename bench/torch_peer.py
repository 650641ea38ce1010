"""PyTorch CPU as a peer: the same tick written with torch tensors, two ways.

Both compute exactly rtcldl's tick on the bench nets (``lag=1``): learn from
``E_t`` against the previous forward pass, then run every predictor through
the biquad bank (transposed direct form II, the bank's own SOS
coefficients), the forward pass and ``A_P = c . y``; float64 throughout,
started from the rtcldl learner's own initial weights.

* ``nograd``: hand-written ops under ``torch.no_grad()``: the deltas
  ``delta^L = E (1 - y^2)``, ``delta^l = (1 - y_l^2) (W^{l+1})^T delta^{l+1}``
  and the in-place update ``W.addr_(delta, x, alpha=eta)``.
* ``autograd``: the weights are leaf tensors, an ``torch.optim.SGD`` with
  ``lr = eta`` and ``maximize=True`` steps on the objective ``E_t sum(y)``
  of the stored forward pass: its gradient is ``delta (x) Lambda`` above, so
  the update is the closed-loop rule itself, with the graph built, walked
  and freed on every tick.

The filter bank is not learned, so it runs outside the graph in both.  Their
actions match rtcldl's to rounding (``agreement`` measures it); torch is a
bench-only peer, never a dependency.
"""
from __future__ import annotations

import numpy as np

INSTALL = ("pip install torch --index-url https://download.pytorch.org/whl/cpu (bench-only; "
           "the CPU-only build, much smaller than PyPI's default with CUDA)")


def available() -> str | None:
    """None if torch imports, else a sentence saying how to install it."""
    try:
        import torch  # noqa: F401
    except ImportError:
        return f"not installed: {INSTALL}"
    return None


class TorchTick:
    """rtcldl's tick for ``learner``'s configuration, in torch (``mode`` "nograd" or "autograd")."""

    def __init__(self, learner, P: np.ndarray, E: np.ndarray, mode: str):
        import torch

        if mode not in ("nograd", "autograd"):
            raise ValueError(f"mode must be 'nograd' or 'autograd', got {mode!r}")
        net, bank = learner.network, learner.filterbank
        if set(net.activations) != {"tanh"} or net.propagation != "backprop" or learner.lag != 1:
            raise ValueError("the torch peer implements tanh layers, backprop and lag=1 only")
        self.torch, self.mode = torch, mode
        f64 = torch.float64
        sos = torch.tensor(bank.sos, dtype=f64)
        self.b0, self.b1, self.b2, self.a1, self.a2 = (sos[:, j] for j in (0, 1, 2, 4, 5))
        self.z0 = torch.zeros(bank.n_channels, bank.n_filters, dtype=f64)
        self.z1 = torch.zeros_like(self.z0)
        self.W = [torch.tensor(w, dtype=f64, requires_grad=(mode == "autograd")) for w in net.weights]
        self.eta = [float(v) for v in net.learning_rate]
        self.c = torch.tensor(learner.output_weights, dtype=f64)
        if mode == "autograd":
            self.opt = torch.optim.SGD([{"params": [w], "lr": lr} for w, lr in zip(self.W, self.eta)],
                                       lr=self.eta[0], maximize=True)
        self.rows = [torch.from_numpy(np.ascontiguousarray(r)) for r in P]
        self.errs = [float(e) for e in E]
        self.T = len(self.rows)
        self.xs: list = []  # each layer's input in the last forward pass
        self.ys: list = []  # each layer's output

    def _bank(self, x):
        xc = x.unsqueeze(1)  # (m, 1) against (K,) coefficients -> (m, K)
        y = self.b0 * xc + self.z0
        self.z0 = self.b1 * xc - self.a1 * y + self.z1
        self.z1 = self.b2 * xc - self.a2 * y
        return y.reshape(-1)  # channel-major, as rtcldl

    def _learn_nograd(self, e: float):
        W, xs, ys = self.W, self.xs, self.ys
        d = e * (1.0 - ys[-1] * ys[-1])
        for l in range(len(W) - 1, -1, -1):
            d_below = (1.0 - ys[l - 1] * ys[l - 1]) * (W[l].t() @ d) if l > 0 else None
            W[l].addr_(d, xs[l], alpha=self.eta[l])
            d = d_below

    def _learn_autograd(self, e: float):
        self.opt.zero_grad(set_to_none=True)
        (e * self.ys[-1].sum()).backward()
        self.opt.step()

    def _forward(self, u):
        self.xs, self.ys = [], []
        a = u
        for w in self.W:
            self.xs.append(a)
            a = self.torch.tanh(w @ a)
            self.ys.append(a)
        return a

    def tick(self, x, e: float) -> float:
        torch = self.torch
        if self.mode == "nograd":
            with torch.no_grad():
                if self.ys:
                    self._learn_nograd(e)
                y = self._forward(self._bank(x))
                return float(self.c @ y)
        if self.ys:
            self._learn_autograd(e)
        with torch.no_grad():
            u = self._bank(x)
        y = self._forward(u)
        with torch.no_grad():
            return float(self.c @ y)

    def run(self, n: int, start: int = 0) -> float:
        """Run ``n`` ticks of the prepared signals; return the last ``A_P``."""
        rows, errs, T, tick = self.rows, self.errs, self.T, self.tick
        a = 0.0
        for t in range(start, start + n):
            a = tick(rows[t % T], errs[t % T])
        return a


def agreement(learner_factory, P: np.ndarray, E: np.ndarray, mode: str) -> float:
    """Largest ``|A_P(torch) - A_P(rtcldl)|`` over the ticks of ``P, E`` from the same start."""
    ref = learner_factory().run(P, E)
    peer = TorchTick(learner_factory(), P, E, mode)
    got = np.array([peer.tick(peer.rows[t], peer.errs[t]) for t in range(len(P))])
    return float(np.max(np.abs(got - ref)))


def threads() -> int:
    import torch

    return int(torch.get_num_threads())

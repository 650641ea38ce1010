"""Check 4deep: the gradient-following learner on a deep (tanh [4, 1]) network.

The accumulated update of ``ClosedLoopLearner(loop_response=h)`` over a window
(tiny eta, the learner flushed with zero error after the window) against
``-dJ/dw`` by central finite differences of the closed loop, for every weight
of a two-layer tanh net, over the gradient check's loops and five seeds.
"""
from __future__ import annotations

import numpy as np

import rtcldl

from .checks import SEEDS, CheckResult
from .gradient import GRAD_LOOPS, NETS, _cos, _flat, adjoint_response, fd_gradient, flush_learner
from .linear_loop import disturbance, make_bank, run_loop


def adjoint_update(spec, d, weights, net_kind: str = "tanh", eta: float = 1e-9, mode: str = "incremental"):
    """The learner's accumulated update over the window ``d`` from ``weights``, per unit eta."""
    fb = make_bank()
    net = rtcldl.Network(n_inputs=fb.n_outputs, **NETS[net_kind], learning_rate=eta, seed=0, bias=False)
    net.set_weights(weights)
    h = adjoint_response(spec, d.size)
    learner = rtcldl.ClosedLoopLearner(fb, net, lag=1, loop_response=h, adjoint=mode)
    run_loop(spec, d, controller=learner.step)
    flush_learner(learner, h.size)
    return (_flat(learner.network.weights) - _flat(weights)) / eta


def check_adjoint_deep(n: int = 300, seeds=SEEDS, loops=GRAD_LOOPS, fd_step: float = 1e-4):
    """Cosine of the update with -dJ/dw (FD) for the tanh [4, 1] net; both adjoint modes."""
    rows = []
    for seed in seeds:
        d = disturbance(n, seed + 40)
        ref = rtcldl.Network(n_inputs=5, **NETS["tanh"], learning_rate=0.0, seed=seed + 7, init="uniform_symmetric")
        w = ref.weights
        for spec in loops:
            descent = -fd_gradient(spec, d, "tanh", w, fd_step)
            for mode in ("incremental", "delayed"):
                rows.append({"seed": seed, "loop": spec.label, "mode": mode,
                             "cos": _cos(adjoint_update(spec, d, w, mode=mode), descent)})
    cos = np.array([r["cos"] for r in rows])
    worst = rows[int(np.argmin(cos))]
    ok = cos >= 0.99
    return [CheckResult(
        name="4 gradient-following learner: cos with -dJ/dw >= 0.99, tanh [4, 1] net",
        equation="cos(sum_t dw_t, -dJ/dw) >= 0.99,  J = 1/2 sum E^2 (central FD)",
        measured=float(cos.min()), tolerance=0.99, passed=bool(np.all(ok)), key="4-deep",
        note=(f"{len(rows)} cases: {len(loops)} loops x {len(seeds)} seeds x both modes (incremental, delayed), "
              f"{n}-tick window, eta = 1e-9, h = T_R's impulse response over the window, learner flushed with zero "
              f"error for K ticks after it; cos >= 0.99 in {int(ok.sum())}/{ok.size}; median {np.median(cos):.6f}; "
              f"worst {worst['loop']}, seed {worst['seed']}, {worst['mode']}; FD step {fd_step:g} over all "
              f"{_flat(w).size} weights"),
    )], {"rows": rows}

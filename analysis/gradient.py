"""Check 4 (the gradient, paper eqs. 4 and 16) and check 8 (eq. 15 as a correlation).

Equation numbers are those of the paper as it compiles (see :mod:`.paper`).

The cost of a run is ``J(w) = sum_t E_t^2`` with the network frozen at
weights ``w``. Its exact gradient in z-space is

    dJ/dw = sum_t 2 E_t (T_R * g_w)_t,     g_w(t) = dA_P(t)/dw,

i.e. 2E correlated with T_R applied to the network's gradient signal. The
network's gradient signal comes from rtcldl itself: with learning rate 0,
``Network.learn(1.0)`` leaves ``delta^l = dy/ds^l`` in ``internal_errors``,
and ``dy/dW^l = delta^l (x) Lambda^{l-1}``.
"""
from __future__ import annotations

import functools

import numpy as np

import rtcldl

from .checks import CheckResult, _within, claim
from .linear_loop import LoopSpec, disturbance, fixed_action_error, forced, make_bank, make_learner, run_loop

GRAD_LOOPS = (LoopSpec("delay", 1, 0.5), LoopSpec("delay", 2, 0.9),
              LoopSpec("integrator", 1, 0.5), LoopSpec("integrator", 2, 0.9))

NETS = {
    "linear": dict(layer_sizes=(1,), activation="linear"),
    "tanh": dict(layer_sizes=(4, 1), activation="tanh"),
}


def _flat(ws) -> np.ndarray:
    return np.concatenate([np.asarray(w).ravel() for w in ws])


def _unflat(v: np.ndarray, like) -> list[np.ndarray]:
    out, i = [], 0
    for w in like:
        out.append(v[i:i + w.size].reshape(w.shape).copy())
        i += w.size
    return out


def cost(spec: LoopSpec, d: np.ndarray, net_kind: str, weights) -> tuple[float, np.ndarray]:
    """``J = sum E^2`` of a run with the network frozen at ``weights``; also E."""
    learner = make_learner(**NETS[net_kind], seed=0)
    learner.network.set_weights(weights)
    learner.learning = False
    run = run_loop(spec, d, controller=learner.step)
    return float(np.sum(run.e ** 2)), run.e


def gradient_signal(d: np.ndarray, net_kind: str, weights) -> np.ndarray:
    """``g(t) = dA_P(t)/dw`` for every weight, shape ``(n, n_weights)``, via rtcldl."""
    u = make_bank().run(d.reshape(-1, 1))
    net = rtcldl.Network(n_inputs=u.shape[1], **NETS[net_kind], learning_rate=0.0, seed=0)
    net.set_weights(weights)
    g = np.zeros((d.size, _flat(weights).size))
    for t in range(d.size):
        net.forward(u[t])
        net.learn(1.0)  # learning rate 0: only the deltas are computed
        deltas = net.internal_errors
        inputs = [u[t]] + net.layer_outputs[:-1]
        g[t] = np.concatenate([np.outer(dl, x).ravel() for dl, x in zip(deltas, inputs)])
    return g


def zspace_gradient(spec: LoopSpec, e: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``sum_t 2 E_t (T_R * g)_t`` with T_R from rtcldl.zspace (python-control)."""
    t_r = spec.zspace().T_R
    return np.array([2.0 * np.dot(e, forced(t_r, g[:, i])) for i in range(g.shape[1])])


def fd_gradient(spec, d, net_kind, weights, h: float) -> np.ndarray:
    """Central finite differences of ``J``, re-running the closed loop for each."""
    w0 = _flat(weights)
    out = np.zeros(w0.size)
    for i in range(w0.size):
        wp, wm = w0.copy(), w0.copy()
        wp[i] += h
        wm[i] -= h
        out[i] = (cost(spec, d, net_kind, _unflat(wp, weights))[0]
                  - cost(spec, d, net_kind, _unflat(wm, weights))[0]) / (2.0 * h)
    return out


def check_gradient(n: int = 400, seed: int = 0, loops=GRAD_LOOPS):
    """Check 4: finite-difference gradient against the z-space prediction."""
    d = disturbance(n, seed + 4)
    results, fig = [], {"rows": []}
    abs_dev = []  # (net, loop, relative deviation of the 2|E| form, fraction of ticks with E < 0)
    for net_kind, h, key in (("linear", 1e-3, "4-linear"), ("tanh", 1e-4, "4-tanh")):
        worst, where, naive_best = 0.0, "", np.inf
        for spec in loops:
            ref = rtcldl.Network(n_inputs=5, **NETS[net_kind], learning_rate=0.0, seed=seed + 7,
                                 init="uniform_symmetric")
            w = ref.weights
            _, e = cost(spec, d, net_kind, w)
            g = gradient_signal(d, net_kind, w)
            pred = zspace_gradient(spec, e, g)
            fd = fd_gradient(spec, d, net_kind, w, h)
            rel = float(np.linalg.norm(fd - pred) / np.linalg.norm(pred))
            # The same prediction with T_R replaced by 1 (or by -1, rtcldl's sign): how far off is it?
            naive = 2.0 * (e @ g)
            naive_best = min(naive_best, float(min(np.linalg.norm(fd - naive), np.linalg.norm(fd + naive))
                                               / np.linalg.norm(fd)))
            # Eqs. 3, 5, 14, 16 as printed: 2|E| where d(E^2)/dE = 2E.
            printed = np.array([2.0 * np.dot(np.abs(e), forced(spec.zspace().T_R, g[:, i])) for i in range(g.shape[1])])
            abs_dev.append((net_kind, spec.label, float(np.linalg.norm(fd - printed) / np.linalg.norm(fd)),
                            float(np.mean(e < 0))))
            fig["rows"].append((net_kind, spec.label, rel))
            if rel >= worst:
                worst, where = rel, spec.label
        n_w = _flat(w).size
        results.append(CheckResult(
            name=f"4 gradient (eqs. 4, 16 with 2E), {net_kind} net" + (" [4, 1]" if net_kind == "tanh" else " [1]"),
            equation="d(sum E^2)/dw = sum 2E (T_R * dA_P/dw)",
            measured=worst, tolerance=1e-4, passed=_within(worst, 1e-4), key=key,
            note=(f"|FD - z-space| / |z-space| over all {n_w} weights, central differences h={h:g}, "
                  f"{len(loops)} loops x {n} ticks; worst: {where}; with T_R replaced by +-1 the "
                  f"prediction is off by a relative {naive_best:.3g} or more"),
        ))
    best = min(abs_dev, key=lambda r: r[2])
    results.append(claim(CheckResult(
        name="4 eqs. 3, 5, 14, 16 as printed (2|E|)",
        equation="dC/dw = 2|E| dE/dw,  dC/dA_P = 2|E| T_R",
        measured=best[2], tolerance=1e-4, passed=_within(max(r[2] for r in abs_dev), 1e-4), key="4-abs",
        note=(f"|FD - 2|E|-form| / |FD| over the same {len(abs_dev)} (net, loop) cases as the gradient rows; "
              f"best {best[2]:.3g} ({best[0]} net, {best[1]}), worst {max(r[2] for r in abs_dev):.3g}; E < 0 at "
              f"{min(r[3] for r in abs_dev):.0%}-{max(r[3] for r in abs_dev):.0%} of ticks, where |E| flips the "
              "sign of the term. The derivative of C = |E|^2 = E^2 (E real) is 2E; eq. 8 has the same slip in the "
              "open-loop form (-2|A_P^d - A_P| for -2 E_o)")),
        "dC/dw = 2E dE/dw,  dC/dA_P = 2E T_R  (the gradient rows above use this form)"))
    return results, fig


# ---------------------------------------------------------------- cosine sweep
@functools.lru_cache(maxsize=None)
def stability_limit(family: str, delay: int) -> float:
    """Largest stable P gain of the family (bisection on rtcldl.zspace's stability)."""
    lo, hi = 0.0, 4.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if LoopSpec(family, delay, mid).zspace().stability().stable:
            lo = mid
        else:
            hi = mid
    return lo


BANKS = {"resonator": 5, "delay": 8}  # bank kind -> number of filters / taps


def update_direction(spec: LoopSpec, d: np.ndarray, error_filter=None, eta: float = 1e-10,
                     bank: str = "resonator") -> np.ndarray:
    """The weight change rtcldl's learner applies over a run from w = 0, per unit eta.

    ``eta`` is so small that the loop hardly changes: this is the learner's
    update direction at ``w = 0``."""
    learner = make_learner(n_filters=BANKS[bank], bank=bank, learning_rate=eta, init="zeros",
                           error_filter=error_filter, lag=1)
    run_loop(spec, d, controller=learner.step)
    return _flat(learner.network.weights) / eta


def cosine_sweep(n: int = 1000, seed: int = 0, delays=(1, 2, 3, 4),
                 fractions=(0.0, 0.1, 0.25, 0.5, 0.75, 0.85, 0.9, 0.95, 0.97), bank: str = "resonator",
                 seeds=None, rules=("T_R=1", "T_R filter")):
    """Cosine between each rule's update and the true descent direction -dJ/dw (central FD of the loop).

    For both Q_R families, loop delays ``delays`` and P gains at ``fractions``
    of the stability limit; the network is the linear one over the paper's
    resonator bank (or a delay line, ``bank="delay"``), at ``w = 0`` (the
    start of learning). ``seeds`` (default: ``[seed]``) draws one disturbance
    per seed; every row carries its seed. ``rules`` may include ``"adjoint"``
    (the gradient-following learner, ``loop_response`` = T_R's impulse response).
    """
    from rtcldl.zspace import design_error_filter

    seeds = [seed] if seeds is None else list(seeds)
    rows = []
    data = {}
    for sd in seeds:
        d = disturbance(n, sd + 5)
        data[sd] = (d, make_bank(BANKS[bank], bank).run(d.reshape(-1, 1)))  # dA_P/dW of the linear net
    for family in ("delay", "integrator"):
        for dl in delays:
            hmax = stability_limit(family, dl)
            for r in fractions:
                spec = LoopSpec(family, dl, r * hmax)
                loop = spec.zspace()
                # H_R = 0 on the integrator: T_R = -Q_R keeps the pole at 1, no stable filter.
                filt = (design_error_filter(loop).sos if "T_R filter" in rules and loop.stability().stable
                        else None)
                h = adjoint_response(spec, n) if "adjoint" in rules else None
                for sd in seeds:
                    d, g = data[sd]
                    e = run_loop(spec, d).e  # w = 0: A_P = 0
                    descent = -fd_linear(spec, d, g)
                    row = {"family": family, "delay": dl, "fraction": r, "gain": spec.gain, "bank": bank,
                           "seed": sd}
                    # Eq. 16 with T_R = +1 substituted literally: descent would be dw ~ -E x Lambda.
                    row["literal T_R=+1"] = _cos(-(e @ g), descent)
                    for name in rules:
                        if name == "T_R=1":
                            upd = update_direction(spec, d, None, bank=bank)
                        elif name == "T_R filter":
                            if filt is None:
                                row[name] = float("nan")
                                continue
                            upd = update_direction(spec, d, filt, bank=bank)
                        elif name == "adjoint":
                            upd = adjoint_direction(spec, d, bank=bank, h=h)
                        else:
                            raise ValueError(f"unknown rule {name!r}")
                        row[name] = _cos(upd, descent)
                    rows.append(row)
    return rows


def fd_linear(spec: LoopSpec, d: np.ndarray, u: np.ndarray, step: float = 1.0) -> np.ndarray:
    """dJ/dw at w = 0 of the linear net ``A_P = w.u(t)`` by finite differences of the simulated loop.

    The loop is simulated in the time domain (:func:`fixed_action_error`, the
    hand-written difference equation, not python-control). It is linear, so E is affine in ``w``:
    ``E(step e_i) - E(0) = step G_i``
    exactly (up to rounding), and ``dJ/dw_i = 2 sum_t E_t G_i(t)`` with
    ``J = sum E^2``: one extra run per weight.
    """
    zero = np.zeros(d.size)
    e0 = fixed_action_error(spec, d, zero)
    out = np.zeros(u.shape[1])
    for i in range(u.shape[1]):
        g = (fixed_action_error(spec, d, step * u[:, i]) - e0) / step
        out[i] = 2.0 * float(np.dot(e0, g))
    return out


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))


def adjoint_response(spec: LoopSpec, n: int) -> np.ndarray:
    """``h[k] = dE_t/dA_P(t-k)`` of the test loop, from rtcldl.zspace."""
    from rtcldl.zspace import loop_response

    return loop_response(spec.zspace(), n)


def adjoint_direction(spec: LoopSpec, d: np.ndarray, eta: float = 1e-10, bank: str = "resonator",
                      k: int | None = None, h: np.ndarray | None = None) -> np.ndarray:
    """The accumulated update of ``ClosedLoopLearner(loop_response=h)`` over the window, per unit eta.

    The learner sees E for the ``n`` ticks of the window and 0 after them, and
    runs ``K - 1`` ticks more, so that every pass of the window has been back-
    propagated with its full ``sum_k h_k E_{s+k}`` restricted to the window: its
    update is then the gradient of the window's J (up to truncating h at K).
    """
    n = d.size
    if h is None:
        h = adjoint_response(spec, n if k is None else k)
    k = h.size
    # The delayed mode: one back-propagation per tick (the incremental one, K per tick, sums to the same
    # gradient; check 4deep compares both).
    learner = make_learner(n_filters=BANKS[bank], bank=bank, learning_rate=eta, init="zeros", lag=1,
                           loop_response=h, adjoint="delayed")
    run = run_loop(spec, d, controller=learner.step)
    flush_learner(learner, k)
    del run
    return _flat(learner.network.weights) / eta


def flush_learner(learner, ticks: int) -> None:
    """Feed zero predictors and zero error for ``ticks`` ticks (ends a window)."""
    p = np.zeros(learner.filterbank.n_channels)
    for _ in range(ticks):
        learner.step(p, 0.0)


def check_descent(rows) -> list[CheckResult]:
    """Is each update rule a descent direction across the sweep (per filter bank, over seeds)?"""
    out = []
    banks = sorted({r["bank"] for r in rows}, key=lambda b: list(BANKS).index(b))
    for bank in banks:
        out += _descent(bank, [r for r in rows if r["bank"] == bank])
    return out


_RULE_TEXT = {
    "T_R=1": ("4-cos-paper", "dw ~ E x Lambda", "claim",
              "not a descent direction everywhere; the gradient is loop_response (delayed adjoint)"),
    "T_R filter": ("4-cos-filter", "dw ~ (F*E) x Lambda, F ~ -T_R", "claim",
                   "F*E weights the cross-spectrum with F, the gradient with conj(T_R): use loop_response"),
    "adjoint": ("4-cos-adjoint", "dw ~ -(sum_k h_k E_{s+k}) x Lambda_s", "check", ""),
}


def _descent(bank: str, rows) -> list[CheckResult]:
    out = []
    what = "resonator bank (T 3..10, Q 0.51)" if bank == "resonator" else f"delay line ({BANKS[bank]} taps)"
    bank_name = "resonator" if bank == "resonator" else "delay-line"
    seeds = sorted({r["seed"] for r in rows})
    for name, (kbase, rule, kind, corrected) in _RULE_TEXT.items():
        if not any(name in r for r in rows):
            continue
        rows_ok = [r for r in rows if np.isfinite(r.get(name, np.nan))]
        cos = np.array([r[name] for r in rows_ok])
        tol = 0.99 if name == "adjoint" else 0.0
        good = cos >= tol if name == "adjoint" else cos > 0.0
        bad = [r for r, ok in zip(rows_ok, good) if not ok]
        worst = rows_ok[int(np.argmin(cos))]
        places = sorted({f"{r['family']} d={r['delay']} H={r['gain']:.2f}" for r in bad})
        where = ", ".join(places[:6]) + ("" if len(places) <= 6 else f" and {len(places) - 6} more")
        loops = len({(r["family"], r["delay"], r["fraction"]) for r in rows_ok})
        verdict = f"cos >= {tol:g}" if name == "adjoint" else "cos > 0"
        res = CheckResult(
            name=(f"4 gradient-following learner: cos with -dJ/dw >= 0.99, {bank_name} bank" if name == "adjoint"
                  else f"4 {name} update is a descent direction, {bank_name} bank"),
            equation=f"cos(dw_rule, -dJ/dw) {'>= 0.99' if name == 'adjoint' else '> 0'}  (rule: {rule})",
            measured=float(cos.min()), tolerance=tol, passed=bool(np.all(good)), key=f"{kbase}-{bank}", kind=kind,
            corrected=corrected,
            note=(f"measured = worst cosine over {loops} loops x {len(seeds)} seeds {seeds} (delay & integrator, "
                  f"Q_R delay {min(r['delay'] for r in rows)}-{max(r['delay'] for r in rows)}, H_R 0-97% of the "
                  f"stability limit), linear net over the {what}, w = 0, lag=1; {verdict} holds in "
                  f"{int(np.sum(good))}/{cos.size} ({np.mean(good):.0%}); median {np.median(cos):.3f}; worst at "
                  f"{worst['family']} d={worst['delay']} H={worst['gain']:.2f} seed {worst['seed']}"
                  + (f"; fails at: {where}" if bad else "")
                  + (f"; for comparison, T_R = +1 substituted literally into eq. 16 (dw ~ -E x Lambda) has "
                     f"median cosine {np.median([r['literal T_R=+1'] for r in rows]):.3f}"
                     if name == "T_R=1" else "")),
        )
        out.append(res)
    return out


# ---------------------------------------------------------------- check 8
def _recording(learner, u: np.ndarray):
    """``learner.step`` that also stores the bank's output u(t) (the inputs of tick t's forward pass)."""
    tick = iter(range(u.shape[0]))

    def controller(p, e):
        a = learner.step(p, e)
        u[next(tick)] = learner.filterbank.output
        return a

    return controller


def check_eq14(n: int = 800, seed: int = 0, spec: LoopSpec = LoopSpec("integrator", 1, 0.5)):
    """Check 8: rtcldl's accumulated update equals eta x the z^0 coefficient of Phi(z) Lambda(z^-1)."""
    from rtcldl.zspace import design_error_filter

    d = disturbance(n, seed + 6)
    eta = 1e-3
    worst, notes = 0.0, []
    for lag in (0, 1):
        for label, ef in (("T_R=1", None), ("T_R filter", design_error_filter(spec.zspace()))):
            learner = make_learner(learning_rate=eta, init="zeros", error_filter=None if ef is None else ef.sos,
                                   lag=lag)
            u = np.zeros((n, learner.filterbank.n_outputs))
            run = run_loop(spec, d, controller=_recording(learner, u))
            dw = _flat(learner.network.weights)
            phi = run.e if ef is None else ef.apply(run.e)  # the error the network sees
            # Phi(z) Lambda(z^-1) is the cross-correlation; its z^-k coefficient is sum_t phi[t] u[t-k].
            corr = np.array([np.correlate(phi, u[:, i], mode="full")[n - 1 + lag] for i in range(u.shape[1])])
            rel = float(np.linalg.norm(dw - eta * corr) / np.linalg.norm(eta * corr))
            if lag == 0:
                worst = max(worst, rel)
                # The literal reading Lambda(-z) = sum u[t] (-z)^-t gives, at z^0, only phi[0] u[0].
                lit = eta * phi[0] * u[0]
                lit_rel = np.linalg.norm(dw - lit) / np.linalg.norm(dw)
                notes.append(f"{label}: {rel:.2g} (literal Lambda(-z): {lit_rel:.2g})")
            else:
                notes.append(f"lag=1 {label} vs z^-1 coefficient: {rel:.2g}")
    return [claim(CheckResult(
        name="8 update = eq. 15 correlation at lag 0",
        equation="sum_t dw_t = eta [Phi(z) Lambda(z^-1)]_{z^0} = eta sum_t Phi_t Lambda_t",
        measured=worst, tolerance=1e-9, passed=_within(worst, 1e-9), key="8",
        note=("Lambda(-z) read as Lambda(z^-1) (time reversal; -s in Laplace terms); linear net over the "
              f"resonator bank, lag=0, eta={eta:g}, {spec.label}; " + "; ".join(notes)),
    ), "Lambda(-z) read as Lambda(z^-1): the lag-0 correlation sum_t Phi_t Lambda_t")], {}

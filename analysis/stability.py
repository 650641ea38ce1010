"""Check 9: when the T_R = 1 rule learns (``rtcldl.zspace.learnstab``) against simulation.

For every loop of the descent sweep (both Q_R families, delays 1-3, three
gains) and both banks, with a one-layer linear net learning with T_R = 1 and
lag = 1:

(a) the phase condition (|angle(-T_R e^{jw lag})| < 90 deg over the bank's
    passband) implies the sign condition (every Re lambda(M) < 0);
(b) along M's most unstable (or slowest) eigen-direction the weights move
    away from (or towards) the fixed point w* = -M^-1 r at the predicted rate
    eta Re lambda_max: growth where the sign condition fails, at any eta;
(c) eta_max = min(-2 Re lambda / |lambda|^2) is necessary: 1.5 eta_max
    diverges in every sign-stable case.
"""
from __future__ import annotations

import warnings

import numpy as np

import rtcldl

from .checks import SEEDS, CheckResult
from .gradient import BANKS, stability_limit
from .linear_loop import LoopSpec, disturbance, make_bank, make_learner, run_loop

N = 6000
ETA = 0.01
POLE = 0.3
SWEEP = tuple((fam, dl, fr) for fam in ("delay", "integrator") for dl in (1, 2, 3) for fr in (0.1, 0.5, 0.9))


def _weights_run(spec, d, bank, eta):
    """Learn with T_R = 1 (lag 1); the weights after every tick (rows after a divergence stay NaN)."""
    learner = make_learner(n_filters=BANKS[bank], bank=bank, learning_rate=eta, init="zeros", lag=1)
    W = np.full((d.size, BANKS[bank]), np.nan)
    tick = iter(range(d.size))
    net = learner.network

    def ctl(p, e):
        a = learner.step(p, e)
        W[next(tick)] = net.weights[0].ravel()
        return a

    try:
        with np.errstate(all="ignore"):
            run_loop(spec, d, controller=ctl)
    except rtcldl.DivergenceError:
        pass
    return W


def _mode_rate(W: np.ndarray, left: np.ndarray, w_star: np.ndarray) -> float:
    """Growth rate per tick of |l^T (w - w*)| (least squares on its log, last two thirds of the run)."""
    c = np.abs((W - w_star) @ left)
    idx = np.nonzero(np.isfinite(c) & (c > 0))[0]
    idx = idx[idx >= W.shape[0] // 3]
    if idx.size < 10:
        return float("nan")
    return float(np.polyfit(idx, np.log(c[idx]), 1)[0])


def analyse_loop(spec: LoopSpec, bank: str, seed: int = 0, n: int = N, eta: float = ETA) -> dict:
    """Prediction and simulation for one loop; see the module notes."""
    from rtcldl.zspace import loop_response
    from rtcldl.zspace.learnstab import learning_rate_bound, phase_condition

    d = disturbance(n, seed + 8, pole=POLE)
    fb = make_bank(BANKS[bank], bank)
    u = make_bank(BANKS[bank], bank).run(d.reshape(-1, 1))
    e0 = run_loop(spec, d).e
    h = loop_response(spec.zspace(), 300)
    b = learning_rate_bound(h, u, e0, lag=1)
    pc = phase_condition(spec.zspace(), fb.sos, lag=1)
    lam, left = np.linalg.eig(b.matrix.T)  # left eigenvectors of M
    i = int(np.argmax(lam.real))
    pred = eta * float(lam[i].real)
    row = {"label": spec.label, "bank": bank, "seed": seed, "phase_ok": pc.holds, "phase_worst": pc.worst_deg,
           "sign_ok": b.sign_ok, "eta_max": b.eta_max, "max_re": float(lam[i].real), "eta": eta,
           "predicted_rate": pred}
    W = _weights_run(spec, d, bank, eta)
    row["measured_rate"] = meas = _mode_rate(W, left[:, i], b.fixed_point)
    row["judged"] = bool(abs(pred) * n >= 2.0)  # slower modes do not change measurably in n ticks
    row["agrees"] = bool(np.isfinite(meas) and np.sign(meas) == np.sign(pred))
    if b.sign_ok:  # necessity of eta_max: 1.5 eta_max must diverge
        Wn = _weights_run(spec, d[: n // 3], bank, 1.5 * b.eta_max)
        last = Wn[np.isfinite(Wn).all(axis=1)]
        row["over_diverges"] = bool(last.shape[0] < Wn.shape[0]
                                    or np.linalg.norm(last[-1]) > 100.0 * np.linalg.norm(b.fixed_point))
    return row


def _spread(rows, growing: bool) -> str:
    r = [x["measured_rate"] / x["predicted_rate"] for x in rows
         if (x["predicted_rate"] > 0) == growing and np.isfinite(x["measured_rate"])]
    return f"{min(r):.3g}..{max(r):.3g}" if r else "none"


def check_stability(quick: bool = False, seeds=SEEDS):
    """Check 9 rows over the sweep, both banks and ``seeds``."""
    sweep = SWEEP[::3] if quick else SWEEP
    seeds = seeds[:1] if quick else seeds
    rows = []
    for bank in BANKS:
        for seed in seeds:
            for fam, dl, fr in sweep:
                spec = LoopSpec(fam, dl, fr * stability_limit(fam, dl))
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    rows.append(analyse_loop(spec, bank, seed))
    implied = [r for r in rows if r["phase_ok"]]
    a_ok = all(r["sign_ok"] for r in implied)
    judged = [r for r in rows if r["judged"]]
    b_ok = bool(judged) and all(r["agrees"] for r in judged)
    ratios = [r["measured_rate"] / r["predicted_rate"] for r in judged if np.isfinite(r["measured_rate"])]
    grow = [r for r in judged if r["predicted_rate"] > 0]
    st = [r for r in rows if r["sign_ok"]]
    c_ok = bool(st) and all(r["over_diverges"] for r in st)
    n_loops = len(rows)
    where = "; ".join(f"{r['bank']} {r['label']} seed {r['seed']}" for r in judged if not r["agrees"])[:400]
    res = [
        CheckResult(
            name="9 phase condition implies the sign condition (T_R = 1, lag 1)",
            equation="|angle(-T_R e^{jw lag})| < 90 deg on the passband => Re lambda(M) < 0",
            measured=float(len(implied)), tolerance=None, passed=a_ok, key="9-phase",
            note=(f"{len(implied)}/{n_loops} (loop, bank, seed) cases meet the phase condition (passband: bank power "
                  f"within 20 dB of its peak), and all of them have every Re lambda(M) < 0: {a_ok}. Sufficient, not "
                  f"necessary: {sum(r['sign_ok'] for r in rows) - len(implied)} more cases pass the sign test on "
                  f"this disturbance (its spectrum weights the phase). A delay-line bank passes every frequency, so "
                  f"a Q_R delay > lag always violates the phase condition")),
        CheckResult(
            name="9 sign condition predicts the growth or decay of T_R = 1 learning",
            equation="l^T (w - w*) ~ exp(eta Re lambda_max t),  w* = -M^-1 r",
            measured=float(np.mean([r["agrees"] for r in judged])) if judged else None, tolerance=1.0,
            passed=b_ok, key="9-sign",
            note=(f"{len(judged)} of {n_loops} cases change measurably (|eta Re lambda_max| x {N} ticks >= 2; the "
                  f"others are too slow to judge), {len(grow)} of them predicted to grow (T_R = 1 diverges at any "
                  f"eta) and the rest to decay; eta = {ETA:g}, D smoothed by a double pole at {POLE:g} (check 5's); "
                  f"the rate of |l^T (w - w*)| along M's most unstable left eigenvector, fitted on the last 2/3 of "
                  f"the run: agree = same sign; measured / predicted rate in "
                  f"{min(ratios) if ratios else float('nan'):.3g}"
                  f"..{max(ratios) if ratios else float('nan'):.3g} (decay: within {_spread(judged, False)}; growth: "
                  f"{_spread(judged, True)}, faster than the first-order-in-eta prediction where the loop delay is "
                  f"long); measured = fraction that agrees" + (f"; disagree: {where}" if not b_ok else ""))),
        CheckResult(
            name="9 eta_max is necessary: 1.5 eta_max diverges",
            equation="eta < eta_max = min(-2 Re lambda / |lambda|^2)",
            measured=float(np.mean([r["over_diverges"] for r in st])) if st else None, tolerance=1.0,
            passed=c_ok, key="9-eta",
            note=(f"every one of the {len(st)} sign-stable cases diverges at 1.5 eta_max (eta_max "
                  f"{min(r['eta_max'] for r in st) if st else float('nan'):.3g}.."
                  f"{max(r['eta_max'] for r in st) if st else float('nan'):.3g}): {c_ok}; measured = the fraction that "
                  f"does. The bound is necessary, not sufficient: the averaged dynamics ignore the loop's memory, so "
                  f"learning can fail below it, most of all near the reflex's stability limit")),
    ]
    return res, {"rows": rows}

"""Check 5: the learning goal in the linear loop (E -> 0, A_P -> A_P^d).

The network is rtcldl's linear one-layer net over a delay-line bank with
taps 0..K-1, K > T: then ``A_P^d[t] = -D[t-T]`` is exactly representable
(weight -1 on tap T), so "E -> 0" is a fair question. The same seed,
disturbance and learning rate are used for ``T_R = 1`` and for the error
filter designed by ``rtcldl.zspace.design_error_filter`` (normalised to unit
DC gain, so the learning rate means the same for both).
"""
from __future__ import annotations

import numpy as np

import rtcldl

from .checks import CheckResult, _within, claim
from .linear_loop import LoopSpec, desired_action, disturbance, make_learner, run_loop

#: Loops whose Q_R delay (1 tick) matches the learner's lag=1 timing: the premise of the rule.
GOAL_LOOPS = (LoopSpec("delay", 1, 0.5), LoopSpec("integrator", 1, 0.5))
#: Reported, not asserted: Q_R delay 2 > lag, where the update uses the wrong tick.
MISMATCH_LOOPS = (LoopSpec("integrator", 2, 0.5),)
POLE = 0.3  # disturbance smoothness: a double pole at 0.3
N_TAPS = 8
ETA = 0.01
WINDOW = 100
TOL = 0.01  # final RMS of E and of E_o, relative to the reflex-only RMS of E and to RMS(A_P^d)


def moving_rms(x: np.ndarray, w: int = WINDOW) -> np.ndarray:
    """RMS over the trailing window of ``w`` ticks (shorter at the start)."""
    c = np.r_[0.0, np.cumsum(x * x)]
    idx = np.arange(1, x.size + 1)
    lo = np.maximum(idx - w, 0)
    return np.sqrt((c[idx] - c[lo]) / (idx - lo))


def convergence_step(e: np.ndarray, reference_rms: float, frac: float = TOL, w: int = WINDOW) -> int | None:
    """First tick after which the moving RMS of E stays <= ``frac * reference_rms``; None if never."""
    above = np.nonzero(moving_rms(e, w) > frac * reference_rms)[0]
    if above.size == 0:
        return 0
    return int(above[-1] + 1) if above[-1] + 1 < e.size else None


def learn_run(spec: LoopSpec, d: np.ndarray, rule: str, eta: float = ETA, seed: int = 0, bank: str = "delay"):
    """Run the loop with learning on; ``rule`` is ``"T_R=1"``, ``"T_R filter"`` or ``"adjoint"``."""
    from rtcldl.zspace import design_error_filter

    kw = {}
    if rule == "T_R filter":
        kw["error_filter"] = design_error_filter(spec.zspace()).sos
    elif rule == "adjoint":
        from rtcldl.zspace import loop_response

        kw["loop_response"] = loop_response(spec.zspace())
    elif rule != "T_R=1":
        raise ValueError(f"rule must be 'T_R=1', 'T_R filter' or 'adjoint', got {rule!r}")
    learner = make_learner(n_filters=N_TAPS if bank == "delay" else 5, bank=bank, learning_rate=eta, init="zeros",
                           seed=seed, lag=1, **kw)
    return run_loop(spec, d, controller=learner.step), learner


def check_learning_goal(n: int = 6000, seed: int = 0, loops=GOAL_LOOPS, eta: float = ETA,
                        mismatch=MISMATCH_LOOPS):
    """Check 5 for the three rules; returns the results and the curves for the figure.

    T_R = 1 and the error filter are claims (their premise is a Q_R delay that
    matches lag = 1); the gradient-following learner is a check on every loop,
    the delay-2 ones included.
    """
    d = disturbance(n, seed + 8, pole=POLE)
    curves, out = {}, []
    for rule, key, corr in (("T_R=1", "5-paper", "use loop_response where the delay exceeds the lag"),
                            ("T_R filter", "5-filter", "use loop_response")):
        res = _goal(d, rule, loops, eta, seed, curves)
        res.key = key
        out.append(claim(res, corr))
    for rule, key in (("T_R=1", "5-paper-d2"), ("T_R filter", "5-filter-d2")):
        if not mismatch:
            continue
        res = _goal(d, rule, mismatch, eta, seed, curves)
        res.key = key
        res.name += ", Q_R delay 2 > lag"
        res.note += "; " + _mismatch_probe(d, rule, mismatch[0], eta, seed)
        out.append(claim(res, "ClosedLoopLearner(loop_response=h) converges here (row 5 gradient-following)"))
    # E reaches 1 % by tick ~3600 in the delay-2 loop; A_P -> A_P^d needs longer: 1.5 n ticks.
    d_long = disturbance(int(1.5 * n), seed + 8, pole=POLE)
    res = _goal(d_long, "adjoint", tuple(loops) + tuple(mismatch), eta, seed, curves)
    res.key = "5-adjoint"
    res.name = "5 learning goal, gradient-following learner (loop_response), Q_R delay 1 and 2"
    out.append(res)
    steps = curves.pop("steps", {})
    return out, {"curves": curves, "steps": steps}


def _goal(d, rule, loops, eta, seed, curves) -> CheckResult:
    """Learn on every loop with one rule; the worst final error decides."""
    n = d.size
    tail = slice(n - 500, n)
    worst, notes = 0.0, []
    for spec in loops:
        ref = run_loop(spec, d)  # reflex only
        rms_ref = float(np.sqrt(np.mean(ref.e[tail] ** 2)))
        try:
            run, _ = learn_run(spec, d, rule, eta, seed)
        except rtcldl.DivergenceError as exc:  # weights would become inf: the worst possible result
            worst = np.inf
            notes.append(f"{spec.label}: diverged ({exc})")
            continue
        ap_d = desired_action(spec, d)
        rel_e = float(np.sqrt(np.mean(run.e[tail] ** 2))) / rms_ref
        rel_o = float(np.sqrt(np.mean((ap_d - run.a_p)[tail] ** 2) / np.mean(ap_d[tail] ** 2)))
        step = convergence_step(run.e, rms_ref)
        # A diverged run (inf/nan) must count as the worst case, not be skipped by max().
        worst = max(worst, rel_e, rel_o) if np.isfinite(rel_e) and np.isfinite(rel_o) else np.inf
        notes.append(f"{spec.label}: step {step if step is not None else 'never'}, "
                     f"RMS E {rel_e:.2g}, RMS E_o {rel_o:.2g}")
        curves[(rule, spec.label)] = moving_rms(run.e) / rms_ref
        curves.setdefault("steps", {})[(rule, spec.label)] = step
    return CheckResult(
        name=f"5 learning goal, {rule}",
        equation="E -> 0 and A_P -> A_P^d",
        measured=worst, tolerance=TOL, passed=_within(worst, TOL), key="5",
        note=(f"final (last 500 ticks) RMS of E / reflex-only RMS and RMS of E_o / RMS of A_P^d, worst over "
              f"{len(loops)} loops; convergence step = first tick after which the {WINDOW}-tick RMS of E "
              f"stays <= {TOL:g} x reflex RMS; linear net, delay-line bank K={N_TAPS}, eta={eta:g}, lag=1, "
              f"D smoothed by a double pole at {POLE:g}. "
              + "; ".join(notes)),
    )


def _mismatch_probe(d, rule: str, spec: LoopSpec, eta: float, seed: int) -> str:
    """Is the Q_R-delay-2 failure a step-size problem, and does the paper's bank avoid it?"""
    tail = slice(d.size - 500, d.size)
    rms_ref = float(np.sqrt(np.mean(run_loop(spec, d).e[tail] ** 2)))
    parts = []
    for eta_i, bank in ((eta / 10.0, "delay"), (eta, "resonator")):
        try:
            run, _ = learn_run(spec, d, rule, eta_i, seed, bank=bank)
            ratio = f"{float(np.sqrt(np.mean(run.e[tail] ** 2))) / rms_ref:.3g}"
        except rtcldl.DivergenceError:
            ratio = "diverged"
        parts.append(f"{bank} bank, eta={eta_i:g}: final RMS E / reflex {ratio}")
    return ("probe: " + "; ".join(parts) + " (above 1: worse than the reflex; the resonator bank cannot "
            "represent A_P^d, so it cannot reach 0)")

"""Checks 1-3 on the linear test loop: eq. 1, T_R and eq. 10/11.

Every check returns a list of :class:`CheckResult` and a dict of arrays for
the report's figures.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Optional

import numpy as np

from .linear_loop import (
    LoopSpec,
    deadbeat_action,
    desired_action,
    disturbance,
    forced,
    make_learner,
    run_loop,
)

N_TICKS = 1000

#: The loop sweep of checks 1-3: both Q_R families, delays 1 and 2, P gains
#: from 0 to within a few per cent of the stability limit (|H| < 1 for the
#: delays; H < 2 and H < 1 for the integrator with delay 1 and 2).
LOOPS: tuple[LoopSpec, ...] = (
    LoopSpec("delay", 1, 0.0), LoopSpec("delay", 1, 0.5), LoopSpec("delay", 1, 0.95),
    LoopSpec("delay", 1, -0.9), LoopSpec("delay", 2, 0.5), LoopSpec("delay", 2, 0.99),
    LoopSpec("integrator", 1, 0.0), LoopSpec("integrator", 1, 0.5), LoopSpec("integrator", 1, 1.0),
    LoopSpec("integrator", 1, 1.98), LoopSpec("integrator", 2, 0.5), LoopSpec("integrator", 2, 0.97),
)


@dataclass
class CheckResult:
    """One line of the verification table (the JSON schema of ``rtcldl analyse``).

    ``kind`` says what a row is about:

    * ``"check"`` - a check of rtcldl (its z-space models, its learners, its
      identification) against an independent simulation: PASS or FAIL. Any
      FAIL, NOT RUN or ERROR makes ``rtcldl analyse`` exit non-zero.
    * ``"claim"`` - a test of a printed claim of the paper or of a learning
      rule's premise (``T_R = 1``, the error filter): HOLDS or DIFFERS, with the
      corrected form in ``corrected``. DIFFERS is a finding, not a fault.
    """

    name: str
    equation: str
    measured: Optional[float]
    tolerance: Optional[float]
    passed: Optional[bool]  # None: not run (check) / no verdict possible
    note: str = ""
    key: str = field(default="", repr=False)  # stable id, e.g. "1", "2-linear"
    kind: str = "check"
    corrected: str = ""

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("key")
        for k in ("measured", "tolerance"):
            if d[k] is not None:
                d[k] = float(d[k])
        d["status"] = status(self)
        return d


def status(r: "CheckResult") -> str:
    """PASS/FAIL (checks), HOLDS/DIFFERS (claims), NOT RUN, or ERROR (the group crashed)."""
    if r.note.startswith("ERROR"):
        return "ERROR"
    if r.passed is None:
        return "NOT RUN"
    if r.kind == "claim":
        return "HOLDS" if r.passed else "DIFFERS"
    return "PASS" if r.passed else "FAIL"


def claim(res: "CheckResult", corrected: str = "") -> "CheckResult":
    """Mark ``res`` as a test of a printed claim (HOLDS/DIFFERS)."""
    res.kind, res.corrected = "claim", corrected
    return res


#: Seeds of every sign or descent verdict (fraction that holds and the worst case are reported).
SEEDS = (0, 1, 2, 3, 4)


def _within(measured: float, tol: float) -> bool:
    return bool(np.isfinite(measured) and measured <= tol)


def _learning_controller(seed: int = 0):
    # A learning tanh network over the paper's resonator bank: A_P is a
    # nonlinear, time-varying function of the past, as in real use.
    return make_learner(layer_sizes=(4, 1), activation="tanh", learning_rate=1e-2, seed=seed, init="uniform")


def setpoint(n: int) -> np.ndarray:
    """A square-wave desired state (period 200 ticks, amplitude 0.5)."""
    return 0.5 * np.sign(np.sin(2 * np.pi * (np.arange(n) + 0.5) / 200.0))


# ------------------------------------------------------------------ check 1
def check_eq1(loops=LOOPS, n: int = N_TICKS, seed: int = 0):
    """Eq. 1: the simulated E against ``forced_response`` of the z-space E."""
    d = disturbance(n, seed)
    s_d = setpoint(n)
    rows, fig = [], {}
    for i, spec in enumerate(loops):
        run = run_loop(spec, d, controller=_learning_controller(seed).step, s_d=s_d)
        e_z = spec.zspace().closed_loop_error(d, run.a_p, s_d).y
        dev = float(np.max(np.abs(run.e - e_z)))
        rows.append((spec.label, dev, float(np.max(np.abs(run.e)))))
        if i == min(7, len(loops) - 1):  # the figure shows one loop
            fig = {"label": spec.label, "e_sim": run.e, "e_z": e_z}
    worst = max(rows, key=lambda r: r[1])
    res = CheckResult(
        name="1 closed-loop error (eq. 1), linear loop",
        equation="E = (S_d - Q_R (D z^-T + A_P)) / (1 + H_R Q_R)",
        measured=worst[1], tolerance=1e-9, passed=_within(worst[1], 1e-9), key="1",
        note=(f"max |dE| over {len(rows)} loops x {n} ticks with a learning tanh net in the loop and a "
              f"square-wave S_d; worst: {worst[0]} (max |E| = {worst[2]:.3g})"),
    )
    fig["rows"] = rows
    return [res], fig


# ------------------------------------------------------------------ check 2
def check_T_R_linear(loops=LOOPS, n: int = 400, t0: int = 50, eps: float = 1.0, seed: int = 0):
    """T_R: the change of E caused by a unit impulse added to A_P at ``t0``."""
    d = disturbance(n, seed + 1)
    rows, fig = [], {}
    for i, spec in enumerate(loops):
        runs = []
        for extra in (None, eps * np.eye(1, n, t0).ravel()):
            learner = make_learner(layer_sizes=(4, 1), activation="tanh", seed=seed, init="uniform")
            learner.learning = False  # A_P must not react to E: T_R is the open path A_P -> E
            runs.append(run_loop(spec, d, controller=learner.step, extra=extra))
        de = (runs[1].e - runs[0].e) / eps
        h = spec.zspace().impulse_response(n - t0).y
        pred = np.r_[np.zeros(t0), h]
        dev = float(np.max(np.abs(de - pred)))
        rows.append((spec.label, dev))
        if i == min(9, len(loops) - 1):
            fig = {"label": spec.label, "dE": de, "h": pred, "t0": t0}
    worst = max(rows, key=lambda r: r[1])
    res = CheckResult(
        name="2 T_R impulse response, linear loop",
        equation="dE/dA_P = T_R = -Q_R / (1 + H_R Q_R)",
        measured=worst[1], tolerance=1e-9, passed=_within(worst[1], 1e-9), key="2-linear",
        note=f"impulse of {eps:g} in A_P at t0={t0}, frozen net; max |dE - T_R impulse| over {len(rows)} loops; "
             f"worst: {worst[0]}",
    )
    fig["rows"] = rows
    return [res], fig


# ------------------------------------------------------------------ check 3
def check_eq10(loops=LOOPS, n: int = N_TICKS, seed: int = 0):
    """Eq. 9 as printed (E = Q_R E_o), corrected (E = -T_R E_o), and eq. 10 (numbers as the paper compiles)."""
    d = disturbance(n, seed + 2)
    rows, fig = [], {}
    for i, spec in enumerate(loops):
        loop = spec.zspace()
        run = run_loop(spec, d, controller=_learning_controller(seed).step)
        e_o = desired_action(spec, d) - run.a_p
        scale = float(np.max(np.abs(run.e)))
        printed = float(np.max(np.abs(run.e - forced(loop.q_r, e_o)))) / scale
        corrected = float(np.max(np.abs(run.e - forced(-loop.T_R, e_o)))) / scale
        rows.append((spec, printed, corrected))
        if i == min(8, len(loops) - 1):
            fig = {"label": spec.label, "e": run.e, "printed": forced(loop.q_r, e_o),
                   "corrected": forced(-loop.T_R, e_o)}
    h0 = [r for r in rows if r[0].gain == 0.0]
    hn = [r for r in rows if r[0].gain != 0.0]
    tol = 1e-9
    p0 = max(r[1] for r in h0)
    pn_worst = max(hn, key=lambda r: r[1])
    pn_best = min(hn, key=lambda r: r[1])
    c_worst = max(rows, key=lambda r: r[2])
    out = [
        claim(CheckResult(
            name="3 eq. 9 as printed, H_R = 0", equation="E = Q_R E_o,  E_o = A_P^d - A_P",
            measured=p0, tolerance=tol, passed=_within(p0, tol), key="3-printed-H0",
            note=f"max |E - Q_R E_o| / max |E| over the {len(h0)} loops with H_R = 0"), "holds as printed"),
        claim(CheckResult(
            name="3 eq. 9 as printed, H_R != 0", equation="E = Q_R E_o",
            measured=pn_best[1], tolerance=tol, passed=_within(pn_worst[1], tol), key="3-printed",
            note=(f"does not hold with a reflex: relative deviation {pn_best[1]:.3g} (best, "
                  f"{pn_best[0].label}) to {pn_worst[1]:.3g} (worst, {pn_worst[0].label}) over "
                  f"{len(hn)} loops; measured = best case")), "E = -T_R E_o = Q_R E_o / (1 + H_R Q_R)"),
        CheckResult(
            name="3 eq. 9 with the feedback term kept (rtcldl.zspace)",
            equation="E = -T_R E_o = Q_R E_o / (1 + H_R Q_R)",
            measured=c_worst[2], tolerance=tol, passed=_within(c_worst[2], tol), key="3-corrected",
            note=f"max relative deviation over all {len(rows)} loops; worst: {c_worst[0].label}"),
    ]
    out.append(claim(_check_iff(loops, n, seed), "holds as printed (with either form of eq. 9)"))
    fig["rows"] = [(r[0].label, r[1], r[2]) for r in rows]
    return out, fig


def _check_iff(loops, n: int, seed: int) -> CheckResult:
    """Eq. 10: E = 0 <=> E_o = 0, both directions by simulation.

    => : the deadbeat A_P (solved from the recursion so that E = 0) equals A_P^d.
    <= : feeding A_P = A_P^d gives E = 0.
    """
    d = disturbance(n, seed + 3)
    worst, where, content = 0.0, "", np.inf
    for spec in loops:
        ap_d = desired_action(spec, d)
        ap_star = deadbeat_action(spec, d)
        run_star = run_loop(spec, d, a_p=ap_star)
        run_d = run_loop(spec, d, a_p=ap_d)
        fwd = max(float(np.max(np.abs(run_star.e))), float(np.max(np.abs(ap_star - ap_d))))
        back = float(np.max(np.abs(run_d.e)))
        # The equivalence has content only if E != 0 when E_o != 0: the reflex-only run.
        content = min(content, float(np.max(np.abs(run_loop(spec, d).e))))
        m = max(fwd, back)
        if m >= worst:
            worst, where = m, spec.label
    return CheckResult(
        name="3 eq. 10, E = 0 <=> E_o = 0", equation="E = 0  <=>  A_P = A_P^d",
        measured=worst, tolerance=1e-9, passed=_within(worst, 1e-9) and content > 0.1, key="3-iff",
        note=("max of |E| and |A_P - A_P^d| for A_P solved from the recursion to force E = 0, and of |E| "
              f"for A_P = A_P^d (unit-RMS D); worst: {where}; reflex-only runs (E_o != 0) reach "
              f"max |E| >= {content:.3g}"),
    )

"""Run the verification, print the table, write JSON and the markdown report.

Entry point for ``rtcldl analyse``: :func:`run_checks`, :func:`format_table`,
:func:`to_json`, :func:`write_report`, :func:`exit_code`.
"""
from __future__ import annotations

import os
import sys
from typing import Any, Callable, Iterable

import numpy as np

from analysis.checks import CheckResult

#: Checks asserted exact: ``rtcldl analyse`` exits non-zero if one fails.
EXACT_KEYS = frozenset({"1", "2-linear", "4-linear"})

# (group, title, runner(quick) -> (results, figdata))
_Group = tuple[str, str, Callable[[bool], tuple[list[CheckResult], dict]]]


def _g1(quick):
    from analysis.checks import check_eq1
    return check_eq1(n=400 if quick else 1000)


def _g2(quick):
    from analysis.checks import check_T_R_linear
    return check_T_R_linear()


def _g2lf(quick):
    from analysis.linefollower import check_T_R_linefollower
    return check_T_R_linefollower()


def _g3(quick):
    from analysis.checks import check_eq10
    return check_eq10(n=400 if quick else 1000)


def _g4(quick):
    from analysis.gradient import check_gradient
    return check_gradient(n=300 if quick else 400)


def _g4cos(quick):
    from analysis.gradient import check_descent, cosine_sweep
    kw = dict(n=400, delays=(1, 3), fractions=(0.0, 0.5, 0.97)) if quick else {}
    rows = cosine_sweep(bank="resonator", **kw) + cosine_sweep(bank="delay", **kw)
    return check_descent(rows), {"rows": rows}


def _g5(quick):
    from analysis.learning import check_learning_goal
    return check_learning_goal(n=6000)  # the T_R filter needs ~4200 ticks on the integrator loop


def _g6(quick):
    from analysis.linefollower import check_linefollower_model
    return check_linefollower_model()


def _g7(quick):
    from analysis.linefollower import check_linefollower_learning
    if quick:
        return check_linefollower_learning(tracks=("wavy",), seeds=(0,), steps=2000)
    return check_linefollower_learning()


def _g8(quick):
    from analysis.gradient import check_eq14
    return check_eq14(n=400 if quick else 800)


GROUPS: tuple[_Group, ...] = (
    ("1", "eq. 1: closed-loop error", _g1),
    ("2", "T_R: impulse response, linear loop", _g2),
    ("2lf", "T_R: impulse response, line follower", _g2lf),
    ("3", "eq. 10/11: closed- vs open-loop error", _g3),
    ("4", "gradient: finite differences", _g4),
    ("4cos", "gradient: is T_R = 1 a descent direction?", _g4cos),
    ("5", "learning goal", _g5),
    ("6", "line follower: Q_R and T_R", _g6),
    ("7", "line follower: learning with the T_R filter", _g7),
    ("8", "eq. 14: update = correlation", _g8),
)


def _progress(total: int):
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is optional: plain lines on stderr
        return None
    return tqdm(total=total, file=sys.stderr, leave=False, unit="check")


def run_checks(only: Iterable[str] | None = None, quick: bool = False,
               progress: bool = True) -> tuple[list[CheckResult], dict[str, Any]]:
    """Run the check groups (all, or those named in ``only``).

    A group that raises is reported as a failed check with the exception in
    its note, never dropped.
    """
    wanted = None if only is None else {str(k) for k in only}
    groups = [g for g in GROUPS if wanted is None or g[0] in wanted]
    if wanted is not None and len(groups) != len(wanted):
        unknown = sorted(wanted - {g[0] for g in GROUPS})
        raise ValueError(f"only: unknown check group(s) {unknown}; choose from {[g[0] for g in GROUPS]}")
    bar = _progress(len(groups)) if progress else None
    results: list[CheckResult] = []
    figs: dict[str, Any] = {}
    for key, title, fn in groups:
        if bar is not None:
            bar.set_description(title)
        elif progress:
            print(f"[analyse] {title} ...", file=sys.stderr, flush=True)
        try:
            res, fig = fn(quick)
        except Exception as exc:  # a crash is a failure to report, not a reason to lose the table
            res, fig = [CheckResult(name=f"{key} {title}", equation="", measured=None, tolerance=None,
                                    passed=False, key=key, note=f"ERROR: {type(exc).__name__}: {exc}")], {}
        results += res
        figs[key] = fig
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return results, figs


def status(r: CheckResult) -> str:
    """PASS, FAIL, INFO (reported only) or NOT RUN."""
    if r.passed is None:
        return "NOT RUN" if r.note.startswith("NOT RUN") else "INFO"
    return "PASS" if r.passed else "FAIL"


def _num(x: float | None) -> str:
    if x is None:
        return "-"
    if x == 0 or (1e-3 <= abs(x) < 1e5):
        return f"{x:.4g}"
    return f"{x:.2e}"


def format_table(results: list[CheckResult]) -> str:
    """The verification table for the terminal: check, measured, tolerance, result."""
    w = max(len(r.name) for r in results)
    lines = [f"{'check':<{w}}  {'measured':>10}  {'tolerance':>10}  result",
             "-" * (w + 32)]
    for r in results:
        tag = status(r) + (" (exact)" if r.key in EXACT_KEYS else "")
        lines.append(f"{r.name:<{w}}  {_num(r.measured):>10}  {_num(r.tolerance):>10}  {tag}")
    return "\n".join(lines)


def to_json(results: list[CheckResult]) -> dict[str, Any]:
    """``{"checks": [{"name", "equation", "measured", "tolerance", "passed", "note"}, ...]}``."""
    return {"checks": [r.as_dict() for r in results]}


def exit_code(results: list[CheckResult]) -> int:
    """1 if a check asserted exact (1, 2-linear, 4-linear) failed or did not run, else 0."""
    for r in results:
        if r.key in EXACT_KEYS and r.passed is not True:
            return 1
    return 0


def summary_table(results: list[CheckResult]) -> str:
    """Markdown table (check, equation, measured, tolerance, result) for the README."""
    rows = ["| check | equation | measured | tolerance | result |", "|---|---|---|---|---|"]
    for r in results:
        eq = r.equation.replace("|", "\\|")
        rows.append(f"| {r.name} | `{eq}` | {_num(r.measured)} | {_num(r.tolerance)} | {status(r)} |")
    return "\n".join(rows)


def findings(results: list[CheckResult], figs: dict[str, Any] | None = None) -> list[str]:
    """Plain statements about T_R = 1 and eq. 10, derived from the results (not hard-coded verdicts)."""
    by = {r.key: r for r in results}
    out = []
    p0, pn, pc, iff = (by.get(k) for k in ("3-printed-H0", "3-printed", "3-corrected", "3-iff"))
    if p0 and pn and pc:
        if p0.passed and not pn.passed and pc.passed:
            out.append(f"Eq. 10 as printed (E = Q_R E_o) holds only without a reflex (H_R = 0, deviation "
                       f"{_num(p0.measured)}); with a reflex it is off by a relative {_num(pn.measured)} (the best of the "
                       f"swept loops with H_R != 0) or more. "
                       f"Keeping the feedback term, E = -T_R E_o = Q_R E_o / (1 + H_R Q_R) holds to "
                       f"{_num(pc.measured)} in every loop.")
        else:
            out.append(f"Eq. 10: printed form at H_R = 0 {status(p0)}, printed form with a reflex {status(pn)}, "
                       f"corrected form {status(pc)} (see the table).")
    if iff:
        out.append(f"Eq. 11 (E = 0 <=> E_o = 0) {'holds' if iff.passed else 'FAILED'} "
                   f"(max deviation {_num(iff.measured)}): the paper's conclusion survives the error in eq. 10.")
    g = by.get("4-linear")
    if g:
        naive = g.note.split("with T_R replaced by +-1 the prediction is off by a relative ")[-1].split(" ")[0]
        out.append(f"The exact gradient (eqs. 4, 15) is 2E correlated with T_R applied to dA_P/dw: finite "
                   f"differences agree to {_num(g.measured)}. With T_R replaced by +-1 the same formula is off by "
                   f"a relative {naive} or more: T_R = 1 gives an update direction, not the gradient.")
    for r in (x for x in results if x.key.startswith("4-cos-")):
        rule = "T_R = 1" if "paper" in r.key else "The T_R error filter"
        bank = r.name.split(", ")[-1]
        verdict = ("a descent direction at every swept loop" if r.passed else
                   "NOT a descent direction everywhere: " + r.note.split("not a descent direction at: ")[-1].split(";")[0])
        out.append(f"{rule} ({bank}): minimum cosine with the true descent direction {_num(r.measured)}, "
                   f"{verdict}.")
    rows = (figs or {}).get("4cos", {}).get("rows") if figs else None
    if rows:
        lit = np.array([x["literal T_R=+1"] for x in rows])
        paper = np.array([x["T_R=1"] for x in rows])
        out.append(f"Sign: eq. 14 as printed steps along +dC/dw (dw = +eta Phi Lambda with Phi = dC/dLambda); "
                   f"with T_R = 1 that is rtcldl's update +E x Lambda (cosine with the true descent direction > 0 "
                   f"at {int(np.sum(paper > 0))}/{paper.size} swept loops). It descends because the true T_R = "
                   f"-Q_R/(1 + H_R Q_R) is negative at low frequency for a positive plant: the two signs cancel, "
                   f"so 'T_R = 1' effectively means -T_R = 1 (rtcldl's error filter models -T_R). Gradient descent "
                   f"dw = -eta dC/dw with T_R = +1 substituted has cosine < 0 at {int(np.sum(lit < 0))}/{lit.size} "
                   f"(median {np.median(lit):.3f})" + (", i.e. it ascends." if np.median(lit) < 0 else "."))
    s1, s2 = by.get("5-paper"), by.get("5-filter")
    if s1 and s2:
        steps = (figs or {}).get("5", {}).get("steps", {})
        conv = "; ".join(f"{rule} on {label}: {'never' if st is None else st}" for (rule, label), st in steps.items())
        out.append(f"Learning goal in the linear loop: T_R = 1 {status(s1)}, T_R filter {status(s2)}"
                   + (f"; convergence step ({conv})" if conv else "") + ".")
    q6, t6, lf2 = by.get("6-Q_R"), by.get("6-T_R"), by.get("2-linefollower")
    if q6 and t6 and q6.measured is not None and t6.measured is not None:
        dyn = q6.note.split("dynamic (pymunk) engine: ")[-1]
        out.append(f"Line follower model (kinematic engine): the derived Q_R fits the open-loop small-signal "
                   f"response with NRMSE {_num(q6.measured)}, T_R the closed-loop one with NRMSE "
                   f"{_num(t6.measured)}" + (f", and T_R's impulse response to {_num(lf2.measured)}"
                                             if lf2 and lf2.measured is not None else "")
                   + f". The dynamic (pymunk) engine is not covered by the kinematic model: {dyn}.")
    e14 = by.get("8")
    if e14:
        lit = e14.note.split("(literal Lambda(-z): ")[-1].split(")")[0] if "literal" in e14.note else "?"
        out.append(f"Eq. 14: reading Lambda(-z) as Lambda(z^-1) (time reversal), the z^0 coefficient of "
                   f"Phi(z) Lambda(z^-1) is the lag-0 correlation sum_t Phi_t Lambda_t, and rtcldl's accumulated "
                   f"lag=0 update equals eta times it to {_num(e14.measured)} ({status(e14)}); read literally "
                   f"(z -> -z) the z^0 coefficient is only Phi_0 Lambda_0, off by a relative {lit}.")
    lf = by.get("7-filter")
    if lf and lf.measured is not None and "Comparison: " in lf.note:
        out.append("Line follower (check 7): " + lf.note.split("Comparison: ", 1)[1] + ".")
    elif lf:
        out.append("Line follower learning (check 7) was not run: " + lf.note)
    return out


def write_report(results: list[CheckResult], figs: dict[str, Any], out_dir: str | os.PathLike) -> str:
    """Write ``report.md``, ``summary.md``, ``checks.json`` and the figures to ``out_dir``."""
    import json

    from analysis import figures

    os.makedirs(out_dir, exist_ok=True)
    try:
        made = figures.make_all(figs, out_dir)
    except ImportError as exc:  # matplotlib is optional: the tables still get written
        print(f"[analyse] no figures: {exc}", file=sys.stderr)
        made = []
    with open(os.path.join(out_dir, "checks.json"), "w") as fh:
        json.dump(to_json(results), fh, indent=2)
    with open(os.path.join(out_dir, "summary.md"), "w") as fh:
        fh.write(summary_table(results) + "\n")
    lines = ["# rtcldl: verification of the z-space derivation", "",
             "Generated by `rtcldl analyse`. Each check compares a printed equation of Daryanavard & Porr "
             "(2020) with a simulation; 'exact' checks must hold to rounding error.", "",
             _versions(), "", "## Summary", "", summary_table(results), "", "## What the numbers show", ""]
    lines += [f"- {s}" for s in findings(results, figs)]
    lines += ["", "## Details", ""]
    for r in results:
        lines += [f"### {r.name}", "", f"`{r.equation}`", "",
                  f"measured {_num(r.measured)}, tolerance {_num(r.tolerance)}: **{status(r)}**", "", r.note, ""]
    lines += ["## Figures", ""]
    for title, fname in made:
        lines += [f"### {title}", "", f"![{title}]({fname})", ""]
    path = os.path.join(out_dir, "report.md")
    with open(path, "w") as fh:
        fh.write("\n".join(lines))
    return path


def _versions() -> str:
    import platform

    import rtcldl

    parts = [f"rtcldl {rtcldl.__version__}", f"numpy {np.__version__}", f"Python {platform.python_version()}"]
    try:
        import control
        parts.insert(1, f"python-control {control.__version__}")
    except ImportError:  # pragma: no cover
        pass
    return "Versions: " + ", ".join(parts)

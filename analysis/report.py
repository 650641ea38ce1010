"""Run the verification, print the table, write JSON and the markdown report.

Entry point for ``rtcldl analyse``: :func:`run_checks`, :func:`format_table`,
:func:`to_json`, :func:`write_report`, :func:`exit_code`.
"""
from __future__ import annotations

import os
import sys
from typing import Any, Callable, Iterable

import numpy as np

from .checks import CheckResult, status

# (group, title, runner(quick) -> (results, figdata))
_Group = tuple[str, str, Callable[[bool], tuple[list[CheckResult], dict]]]


def _g1(quick):
    from .checks import check_eq1
    return check_eq1(n=400 if quick else 1000)


def _g2(quick):
    from .checks import check_T_R_linear
    return check_T_R_linear()


def _g2lf(quick):
    from .linefollower import check_T_R_linefollower
    return check_T_R_linefollower()


def _g3(quick):
    from .checks import check_eq10
    return check_eq10(n=400 if quick else 1000)


def _g4(quick):
    from .gradient import check_gradient
    return check_gradient(n=300 if quick else 400)


def _g4cos(quick):
    from .checks import SEEDS
    from .gradient import check_descent, cosine_sweep
    kw = dict(n=300, delays=(1, 3), fractions=(0.0, 0.5, 0.97)) if quick else dict(n=600)
    rules = ("T_R=1", "T_R filter", "adjoint")
    rows = (cosine_sweep(bank="resonator", seeds=SEEDS, rules=rules, **kw)
            + cosine_sweep(bank="delay", seeds=SEEDS, rules=rules, **kw))
    return check_descent(rows), {"rows": rows}


def _g4deep(quick):
    from .adjoint import check_adjoint_deep
    return check_adjoint_deep(n=200 if quick else 300)


def _g5(quick):
    from .learning import check_learning_goal
    return check_learning_goal(n=6000)  # the T_R filter needs ~4200 ticks on the integrator loop


def _g6(quick):
    from .linefollower import check_linefollower_model
    return check_linefollower_model()


def _g7(quick):
    from .linefollower import check_linefollower_learning
    if quick:
        return check_linefollower_learning(tracks=("wavy",), seeds=(0,), steps=2000)
    return check_linefollower_learning()


def _g8(quick):
    from .gradient import check_eq14
    return check_eq14(n=400 if quick else 800)


def _g9(quick):
    from .stability import check_stability
    return check_stability(quick=quick)


def _g10(quick):
    from .identification import check_identification
    return check_identification()


GROUPS: tuple[_Group, ...] = (
    ("1", "eq. 1: closed-loop error", _g1),
    ("2", "T_R: impulse response, linear loop", _g2),
    ("2lf", "T_R: impulse response, line follower", _g2lf),
    ("3", "eqs. 9/10: closed- vs open-loop error", _g3),
    ("4", "gradient: finite differences; eqs. 3, 5, 14, 16 as printed", _g4),
    ("4cos", "gradient: which rules descend? (5 seeds)", _g4cos),
    ("4deep", "gradient-following learner, deep net", _g4deep),
    ("5", "learning goal", _g5),
    ("6", "line follower: Q_R and T_R", _g6),
    ("7", "line follower: learning with T_R = 1, the filter, the gradient", _g7),
    ("8", "eq. 15: update = correlation", _g8),
    ("9", "when T_R = 1 learning is stable", _g9),
    ("10", "identifying Q_R from the simulation's CSV", _g10),
)

LEGEND = (
    "Legend: PASS/FAIL - a check of rtcldl against an independent simulation; any FAIL, NOT RUN or ERROR "
    "makes `rtcldl analyse` exit 1. HOLDS/DIFFERS - a test of a printed claim of the paper or of a learning "
    "rule's premise; DIFFERS is a finding about the claim (its corrected form is given), not a fault of "
    "rtcldl, and does not change the exit status. ERROR - the group raised; NOT RUN - a dependency is missing."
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


def _num(x: float | None) -> str:
    if x is None:
        return "-"
    if x == 0 or (1e-3 <= abs(x) < 1e5):
        return f"{x:.4g}"
    return f"{x:.2e}"


def exit_code(results: list[CheckResult]) -> int:
    """0 if every rtcldl check (kind ``"check"``) passed; 1 if one failed, crashed or did not run.

    Claims (HOLDS/DIFFERS) never change the exit status.
    """
    for r in results:
        if r.kind == "check" and status(r) != "PASS":
            return 1
        if status(r) == "ERROR":
            return 1
    return 0


def exit_line(results: list[CheckResult]) -> str:
    """One line: the exit status and why."""
    code = exit_code(results)
    checks = [r for r in results if r.kind == "check"]
    claims = [r for r in results if r.kind == "claim"]
    bad = [r.name for r in results if (r.kind == "check" and status(r) != "PASS") or status(r) == "ERROR"]
    differs = sum(status(r) == "DIFFERS" for r in claims)
    s = (f"Exit status {code}: {len(checks) - len(bad)}/{len(checks)} rtcldl checks pass; "
         f"{len(claims) - differs}/{len(claims)} claims hold, {differs} differ.")
    if bad:
        s += " Not passing: " + "; ".join(bad) + "."
    return s


def format_table(results: list[CheckResult]) -> str:
    """The verification table for the terminal, with the legend and the exit status at the end."""
    w = max(len(r.name) for r in results)
    lines = [f"{'row':<{w}}  {'kind':<5}  {'measured':>10}  {'tolerance':>10}  result",
             "-" * (w + 40)]
    for r in results:
        lines.append(f"{r.name:<{w}}  {r.kind:<5}  {_num(r.measured):>10}  {_num(r.tolerance):>10}  {status(r)}")
    lines += ["", LEGEND, exit_line(results)]
    return "\n".join(lines)


def to_json(results: list[CheckResult]) -> dict[str, Any]:
    """``{"checks": [row, ...], "exit_status": int, "legend": str}``; a row has name, kind, equation,
    measured, tolerance, passed, status, corrected and note."""
    return {"checks": [r.as_dict() for r in results], "exit_status": exit_code(results), "legend": LEGEND}


def summary_table(results: list[CheckResult]) -> str:
    """Markdown table (row, kind, equation, measured, tolerance, result, corrected form) with legend."""
    rows = ["| row | kind | equation | measured | tolerance | result | corrected form |",
            "|---|---|---|---|---|---|---|"]
    for r in results:
        eq = r.equation.replace("|", "\\|")
        cor = r.corrected.replace("|", "\\|")
        rows.append(f"| {r.name.replace('|', chr(92) + '|')} | {r.kind} | `{eq}` | {_num(r.measured)} | "
                    f"{_num(r.tolerance)} | {status(r)} | {cor} |")
    rows += ["", LEGEND, "", exit_line(results)]
    return "\n".join(rows)


def findings(results: list[CheckResult], figs: dict[str, Any] | None = None) -> list[str]:
    """Plain statements derived from the rows (not hard-coded verdicts): every claim with its verdict
    and corrected form, then every check that does not pass."""
    out = []
    for r in results:
        if r.kind == "claim" and r.passed is not None:
            s = f"{r.name}: {status(r)} (measured {_num(r.measured)}, tolerance {_num(r.tolerance)})"
            if r.corrected and not r.passed:
                s += f"; corrected: {r.corrected}"
            out.append(s + ".")
    for r in results:
        if r.kind == "check" and status(r) != "PASS":
            out.append(f"rtcldl check {r.name}: {status(r)} - {r.note}")
    return out


def write_report(results: list[CheckResult], figs: dict[str, Any], out_dir: str | os.PathLike) -> str:
    """Write ``report.md``, ``summary.md``, ``checks.json`` and the figures to ``out_dir``."""
    import json

    from . import figures

    os.makedirs(out_dir, exist_ok=True)
    try:
        made = figures.make_all(figs, out_dir)
    except ImportError as exc:  # matplotlib is optional: the tables still get written
        print(f"[analyse] no figures: {exc}", file=sys.stderr)
        made = []
    with open(os.path.join(out_dir, "checks.json"), "w") as fh:
        json.dump(to_json(results), fh, indent=2)
    with open(os.path.join(out_dir, "summary.md"), "w", encoding="utf-8") as fh:
        fh.write(summary_table(results) + "\n")
    lines = ["# rtcldl: verification of the z-space derivation", "",
             "Generated by `rtcldl analyse`. Each row is a check of rtcldl (PASS/FAIL) or a test of a printed "
             "claim of Daryanavard & Porr (2020) or of a learning rule's premise (HOLDS/DIFFERS). Equation "
             "numbers are those of the paper as it compiles.", "",
             _versions(), "", "## Summary", "", summary_table(results), "", "## What the numbers show", ""]
    lines += [f"- {s}" for s in findings(results, figs)]
    lines += ["", "## Details", ""]
    for r in results:
        lines += [f"### {r.name}", "", f"`{r.equation}`", "",
                  f"{r.kind}: measured {_num(r.measured)}, tolerance {_num(r.tolerance)}: **{status(r)}**", "",
                  r.note, ""]
        if r.corrected:
            lines[-1:-1] = [f"Corrected form: {r.corrected}", ""]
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

"""The paper's numbered equations, as the LaTeX source compiles (Daryanavard & Porr 2020).

Every ``equation`` or ``align`` environment without ``\\nonumber`` gets the
next number; :func:`number_equations` counts them in a LaTeX source so that
the table below can be checked against the paper (``tests/test_analysis_paper.py``
does, when the source is available). The analysis rows use these numbers.
Some earlier notes (and DESIGN.md) numbered from eq. 9 on one too high
("eq. 10" for E = Q_R E_o, "eq. 14" for the update rule).
"""
from __future__ import annotations

import re

#: number -> (what it says, the start of its LaTeX body with spaces removed)
EQUATIONS: dict[int, tuple[str, str]] = {
    1: ("closed-loop error E", r"\ac{clE}=S_{d}-Q_{R}"),
    2: ("cost C = |E|^2", r"\acs{clCF}\coloneqq|\acs{clE}|^{2}"),
    3: ("dC/dw = 2|E| dE/dw (prints 2|E|)", r"\frac{\partial\ac{clCF}}{\partial\omega}=2|\ac{clE}|"),
    4: ("dC/dw = dC/dA_P dA_P/dw", r"\acs{IDG}\coloneqq"),
    5: ("dC/dA_P = 2|E| T_R (prints 2|E|)", r"\acs{clG}\coloneqq"),
    6: ("open-loop cost", r"\acs{oCF}\coloneqq|\acs{oE}|^{2}"),
    7: ("open-loop gradient", r"\frac{\partial\acs{oCF}}{\partial\omega}"),
    8: ("open-loop error gradient (prints -2|A_P^d - A_P|)", r"\acs{oG}=2\acs{oE}"),
    9: ("E = Q_R E_o (holds only without a reflex)", r"\ac{clE}&=Q_{R}(Dz^{-T}"),
    10: ("E = 0 <=> E_o = 0", r"Q_{R}\neq0"),
    11: ("forward pass", r"\Lambda_{j}^{\ell}=\Sigma"),
    12: ("network gradient", r"G^{a}_{\omega_{ij}^{\ell}}\coloneqq"),
    13: ("back-propagated network gradient", r"\acs{iG}_{j}^{\ell}\coloneqq"),
    14: ("internal error (prints 2|E|)", r"\acs{iE}_{j}^{\ell}\coloneqq"),
    15: ("update = correlation with Lambda(-z)", r"\Delta\omega^{\ell}_{ij}=\eta"),
    16: ("gradient w.r.t. any weight (prints 2|E|)", r"\frac{\partial\acs{clCF}}{\partial\omega^{\ell}_{ij}}"),
}

_NESTED = re.compile(r"\\begin\{(array|cases|matrix|pmatrix|bmatrix)\}.*?\\end\{\1\}", re.S)
_ENV = re.compile(r"\\begin\{(equation|align)\}(.*?)\\end\{\1\}", re.S)


def number_equations(tex: str) -> list[str]:
    """Bodies (spaces removed, labels dropped) of the numbered displays of ``tex``, in order, one per number."""
    body = tex.split(r"\begin{document}", 1)[-1]
    out = []
    for m in _ENV.finditer(body):
        text = m.group(2)
        if r"\nonumber" in text or r"\notag" in text:
            continue
        text = re.sub(r"\\label\{[^}]*\}", "", text)
        # a row break inside a nested array/cases/matrix does not start a numbered row
        flat = _NESTED.sub(lambda k: k.group(0).replace("\\\\", " "), text)
        rows = [r for r in re.split(r"\\\\", flat) if r.strip()] if m.group(1) == "align" else [flat]
        out += ["".join(r.split()) for r in rows]
    return out


def check_numbering(tex: str) -> list[tuple[int, str]]:
    """``(number, problem)`` for every entry of :data:`EQUATIONS` that is not where the table says."""
    bodies = number_equations(tex)
    bad = []
    for n, (what, start) in EQUATIONS.items():
        key = "".join(start.split())
        if n > len(bodies) or key not in bodies[n - 1]:
            found = [i + 1 for i, b in enumerate(bodies) if key in b]
            bad.append((n, f"{what}: expected as eq. {n}, found as {found or 'nothing'}"))
    return bad

"""``rtcldl analyse``: verify the z-space derivation against simulation.

Runs the checks of ``analysis/`` (installed as ``rtcldl.analysis``): every row
is a check of rtcldl (PASS/FAIL) or a test of a printed claim of the paper or
of a learning rule's premise (HOLDS/DIFFERS, with the corrected form). With
``--out DIR`` it writes a markdown report with figures; with ``--loop FILE``
it analyses your own reflex loop instead. Exit status: 0 if every rtcldl
check passes, 1 if one fails, crashes or cannot run; 2 for a usage problem (a
bad loop file, python-control missing).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def register(subparsers) -> None:
    """Add the ``analyse`` subcommand."""
    p = subparsers.add_parser(
        "analyse", help="verify the z-space derivation (T_R, eqs. 1, 10, 14, 15) against simulation",
        description=__doc__.split("\n\n")[1] if __doc__ else None)
    p.add_argument("--out", metavar="DIR", help="write report.md, summary.md, checks.json and PNG figures here")
    p.add_argument("--json", action="store_true", help="print {\"checks\": [...]} as JSON instead of the table")
    p.add_argument("--only", metavar="GROUPS",
                   help="comma-separated check groups: 1,2,2lf,3,4,4cos,5,6,7,8 (default: all)")
    p.add_argument("--quick", action="store_true", help="shorter runs and sweeps (for smoke tests)")
    p.add_argument("--loop", metavar="LOOP.toml",
                   help="analyse your own reflex loop (see rtcldl.zspace.loopfile): margins, stable gain interval, "
                        "Bode, Nyquist, root locus, gain x delay sweep; with --out DIR the figures and a summary")
    p.add_argument("--analysis-dir", metavar="PATH",
                   help="the analysis/ scripts (default: $RTCLDL_ANALYSIS_DIR, the source tree, ./analysis)")
    p.set_defaults(func=run)


def find_analysis(explicit: str | None = None) -> Path | None:
    """Locate the ``analysis`` package directory."""
    candidates = []
    if explicit:
        candidates.append(Path(explicit))
    if os.environ.get("RTCLDL_ANALYSIS_DIR"):
        candidates.append(Path(os.environ["RTCLDL_ANALYSIS_DIR"]))
    candidates.append(Path(__file__).resolve().parents[2] / "analysis")  # source tree / editable install
    candidates.append(Path.cwd() / "analysis")
    for c in candidates:
        if (c / "report.py").is_file() and (c / "__init__.py").is_file():
            return c.resolve()
    return None


def _installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("rtcldl.analysis") is not None


def _load_report(explicit: str | None, where: Path):
    """The ``report`` module: ``rtcldl.analysis.report`` unless a directory was named."""
    if str(where) == "rtcldl.analysis":
        from rtcldl.analysis import report

        return report
    if str(where.parent) not in sys.path:
        sys.path.insert(0, str(where.parent))
    from analysis import report  # a source tree named by --analysis-dir / RTCLDL_ANALYSIS_DIR

    return report


def run_loop_file(args: argparse.Namespace) -> int:
    """``--loop FILE``: the classical analysis of a user's loop; exit 0, or 2 for a bad file."""
    import json

    try:
        from rtcldl.zspace.loopfile import LoopFileError, load_loop
        from rtcldl.zspace.margins import analyse_loop_file
    except ImportError as exc:
        print(f"rtcldl analyse: {exc}; pip install 'rtcldl[analysis]'", file=sys.stderr)
        return 2
    try:
        lf = load_loop(args.loop)
    except (LoopFileError, OSError) as exc:
        print(f"rtcldl analyse: {exc}", file=sys.stderr)
        return 2
    result = analyse_loop_file(lf)
    text = loop_summary(result)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(text)
    if args.out:
        from rtcldl.zspace.loopplots import write_loop_figures

        os.makedirs(args.out, exist_ok=True)
        figs = write_loop_figures(lf, result, args.out)
        with open(os.path.join(args.out, "loop.json"), "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)
        with open(os.path.join(args.out, "summary.md"), "w", encoding="utf-8") as fh:
            fh.write(f"# Reflex loop: {args.loop}\n\n```\n{text}\n```\n\n"
                     + "".join(f"![{os.path.basename(f)}]({os.path.basename(f)})\n\n" for f in figs))
        print(f"summary: {os.path.join(args.out, 'summary.md')}", file=sys.stderr)
    return 0


def loop_summary(r: dict) -> str:
    """The terminal summary of ``--loop``."""
    m = r["margins"]
    lines = [f"plant: {r['plant']}", f"dt = {r['dt']:g} s, T = {r['T']}, lag = {r['lag']}",
             f"closed loop: {'stable' if r['stable'] else 'UNSTABLE'} (spectral radius {r['spectral_radius']:.4g})",
             "stable gain interval (multiplier k of H_R): "
             + (", ".join(f"[{a:.4g}, {b:.4g}]" if isinstance(a, float) and isinstance(b, float) else f"[{a}, {b}]"
                          for a, b in r["stable_gain_interval"]) or "none"),
             f"gain margin {m['gain_margin']}, phase margin {m['phase_margin_deg']} deg, "
             f"delay margin {m['delay_margin_ticks']} ticks"
             + ("" if m["meaningful"] else f"  (NOT meaningful: {m['reason']})")]
    pc = r["learning_phase_condition"]
    if pc is not None:
        lines.append(f"T_R = 1 learning phase condition: {'holds' if pc['holds'] else 'VIOLATED'} "
                     f"(worst |phase| {pc['worst_deg']:.1f} deg over the bank's passband)"
                     + ("" if pc["holds"] else "; use ClosedLoopLearner(loop_response=h)"))
    if r["loop_response_K"] is not None:
        lines.append(f"loop_response: K = {r['loop_response_K']} samples (rtcldl.zspace.loop_response)")
    sw = r["sweep"]
    lines.append("sweep (rows: extra delay; columns: H_R multiplier " + " ".join(f"{g:g}" for g in sw["gains"])
                 + "): S stable, P phase condition holds")
    for d, srow, prow in zip(sw["delays"], sw["stable"], sw["phase_ok"]):
        lines.append(f"  +{d}: " + " ".join(("S" if s else "-") + ("P" if p else "-") for s, p in zip(srow, prow)))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run the checks (or, with ``--loop``, analyse a loop file); return the exit status."""
    if getattr(args, "loop", None):
        return run_loop_file(args)
    explicit = getattr(args, "analysis_dir", None) or os.environ.get("RTCLDL_ANALYSIS_DIR")
    where = find_analysis(explicit) if explicit or not _installed() else Path("rtcldl.analysis")
    if where is None:
        print("rtcldl analyse: cannot find the analysis/ scripts; run from a source checkout or pass "
              "--analysis-dir", file=sys.stderr)
        return 2
    try:
        import control  # noqa: F401  (checked here for a clear message)
    except ImportError:
        print("rtcldl analyse: python-control is missing; pip install 'rtcldl[analysis]'", file=sys.stderr)
        return 2
    report = _load_report(getattr(args, "analysis_dir", None), where)

    only = None if not args.only else [s.strip() for s in args.only.split(",") if s.strip()]
    try:
        results, figs = report.run_checks(only=only, quick=args.quick, progress=True)
    except ValueError as exc:
        print(f"rtcldl analyse: {exc}", file=sys.stderr)
        return 2
    if args.json:
        import json

        print(json.dumps(report.to_json(results), indent=2))
    else:
        print(report.format_table(results))
    if args.out:
        path = report.write_report(results, figs, args.out)
        print(f"report: {path}", file=sys.stderr)
    return report.exit_code(results)

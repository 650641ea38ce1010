"""``rtcldl analyse``: verify the z-space derivation against simulation.

Runs the checks of the repository's ``analysis/`` scripts (they ship with the
source tree, not with the installed package), prints measured deviation,
tolerance and PASS/FAIL per check, and with ``--out DIR`` writes a markdown
report with figures. Exit status: 0, or 1 if a check asserted exact (1,
2-linear, 4-linear) fails; 2 if the ``analysis`` scripts or python-control
cannot be found.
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


def run(args: argparse.Namespace) -> int:
    """Run the checks; return the exit status."""
    where = find_analysis(getattr(args, "analysis_dir", None))
    if where is None:
        print("rtcldl analyse: cannot find the analysis/ scripts; run from a source checkout or pass "
              "--analysis-dir", file=sys.stderr)
        return 2
    try:
        import control  # noqa: F401  (checked here for a clear message)
    except ImportError:
        print("rtcldl analyse: python-control is missing; pip install 'rtcldl[analysis]'", file=sys.stderr)
        return 2
    if str(where.parent) not in sys.path:
        sys.path.insert(0, str(where.parent))
    from analysis import report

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

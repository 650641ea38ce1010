"""``rtcldl analyse``: JSON schema, table, report files, exit status."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("control")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis import linefollower, report  # noqa: E402
from analysis.checks import CheckResult  # noqa: E402

KEYS = {"name", "equation", "measured", "tolerance", "passed", "note"}


def analyse(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rtcldl.cli", "analyse", *args], capture_output=True,
                          text=True, cwd=cwd or ROOT)


def test_cli_json_schema_and_exit_zero(tmp_path):
    # run from elsewhere: the command must find the analysis/ scripts itself
    p = analyse("--json", "--quick", "--only", "1,3,8", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    assert list(data) == ["checks"]
    names = [c["name"] for c in data["checks"]]
    assert names[0].startswith("1 ") and any(n.startswith("3 eq. 10 as printed, H_R != 0") for n in names)
    for c in data["checks"]:
        assert set(c) == KEYS
        assert c["passed"] in (True, False, None)
    printed = next(c for c in data["checks"] if c["name"].startswith("3 eq. 10 as printed, H_R != 0"))
    assert printed["passed"] is False  # reported honestly, and it does not make the exit status fail


def test_cli_table_and_report(tmp_path):
    out = tmp_path / "rep"
    p = analyse("--quick", "--only", "1,2,3", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "PASS (exact)" in p.stdout and "FAIL" in p.stdout
    assert "measured" in p.stdout.splitlines()[0]
    md = (out / "report.md").read_text()
    assert "| check | equation | measured | tolerance | result |" in md
    assert "Eq. 10 as printed (E = Q_R E_o) holds only without a reflex" in md
    for png in ("fig_eq1.png", "fig_T_R.png", "fig_eq10.png", "bode_linear.png", "pz_linear.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
        assert f"({png})" in md
    assert json.loads((out / "checks.json").read_text())["checks"][0]["name"].startswith("1 ")
    assert (out / "summary.md").read_text().startswith("| check |")


def test_cli_rejects_unknown_group(capsys):
    from rtcldl.cli import build_parser

    args = build_parser().parse_args(["analyse", "--only", "42"])
    assert args.func(args) == 2
    assert "unknown check group" in capsys.readouterr().err


def test_cli_without_analysis_dir(tmp_path, monkeypatch):
    from rtcldl.cli import analyse as cli

    monkeypatch.setattr(cli, "find_analysis", lambda explicit=None: None)
    args = type("A", (), {"analysis_dir": None})()
    assert cli.run(args) == 2


def _r(key, passed):
    return CheckResult(name=key, equation="", measured=0.0, tolerance=1.0, passed=passed, key=key)


def test_exit_code_only_for_exact_checks():
    assert report.exit_code([_r("1", True), _r("2-linear", True), _r("4-linear", True)]) == 0
    assert report.exit_code([_r("1", True), _r("3-printed", False), _r("4-cos-paper-resonator", False)]) == 0
    for key in ("1", "2-linear", "4-linear"):
        assert report.exit_code([_r(key, False)]) == 1
        assert report.exit_code([_r(key, None)]) == 1  # an exact check that did not run is not a pass


def test_failing_group_is_reported_not_dropped(monkeypatch):
    def boom(quick):
        raise RuntimeError("kaboom")

    monkeypatch.setattr(report, "GROUPS", (("1", "eq. 1", boom),))
    res, _ = report.run_checks(progress=False)
    assert len(res) == 1 and res[0].passed is False and "kaboom" in res[0].note
    assert report.exit_code(res) == 1


def test_line_follower_checks_say_not_run_without_the_sim(monkeypatch):
    monkeypatch.setattr(linefollower, "_sim", lambda: (None, "rtcldl.sim not usable: test"))
    for fn in (linefollower.check_T_R_linefollower, linefollower.check_linefollower_model,
               linefollower.check_linefollower_learning):
        res, _ = fn()
        for r in res:
            assert r.passed is None and r.measured is None and r.note.startswith("NOT RUN")
            assert report.status(r) == "NOT RUN"


def test_format_table_marks_exact_checks():
    table = report.format_table([_r("1", True), _r("3-printed", False), _r("7-paper", None)])
    lines = table.splitlines()
    assert lines[2].endswith("PASS (exact)") and lines[3].endswith("FAIL") and lines[4].endswith("INFO")

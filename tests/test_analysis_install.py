"""``rtcldl analyse`` from a wheel installed into a fresh virtualenv (analysis/ ships as rtcldl.analysis)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_under_rtcldl_is_listed_for_setuptools():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "rtcldl").rglob("__init__.py")
             if "__pycache__" not in p.parts}
    assert found <= listed, f"add {sorted(found - listed)} to [tool.setuptools] packages in pyproject.toml"
    assert "rtcldl.analysis" in listed and (ROOT / "analysis" / "report.py").is_file()


def test_wheel_in_a_fresh_venv_runs_analyse_json(tmp_path):
    pytest.importorskip("control")
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)],
                           capture_output=True, text=True)
    if build.returncode != 0:
        pytest.skip(f"cannot build a wheel here (pip or the network to PyPI is unavailable): {build.stderr[-300:]}")
    wheel, = wheels.glob("rtcldl-*.whl")
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.check_output([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                        text=True).strip())
    # The dependencies come from this interpreter's site-packages (a .pth line adds the directory but does
    # not run its .pth files, so a development install of rtcldl there stays invisible): only the wheel
    # provides rtcldl.
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    inst = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q",
                           str(wheel)], capture_output=True, text=True)
    if inst.returncode != 0:
        pytest.skip(f"pip cannot install into another interpreter here: {inst.stderr[-300:]}")
    run_dir = tmp_path / "elsewhere"
    run_dir.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RTCLDL_ANALYSIS_DIR")}
    env["NUMBA_DISABLE_JIT"] = "1"  # no compile of the kernels in the fresh location: the checks run as Python
    where = subprocess.run([str(py), "-c", "import rtcldl.analysis.report as r; print(r.__file__)"],
                           capture_output=True, text=True, cwd=run_dir, env=env)
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(env_dir)
    p = subprocess.run([str(env_dir / "bin" / "rtcldl"), "analyse", "--json", "--quick", "--only", "1"],
                       capture_output=True, text=True, cwd=run_dir, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    data = json.loads(p.stdout)
    assert data["exit_status"] == 0
    assert {c["status"] for c in data["checks"]} <= {"PASS", "HOLDS", "DIFFERS"}
    assert any(c["name"].startswith("1 closed-loop error") and c["status"] == "PASS" for c in data["checks"])

"""Loop files, margins, the stable gain interval, identification, loop_response and the
T_R = 1 learning-stability condition (rtcldl.zspace)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

control = pytest.importorskip("control")

from rtcldl.zspace import (  # noqa: E402
    ReflexLoop,
    delay,
    fit_arx,
    fit_fir,
    integrator,
    loop_response,
)
from rtcldl.zspace.learnstab import learning_rate_bound, phase_condition  # noqa: E402
from rtcldl.zspace.loopfile import LoopFileError, load_loop, parse_loop  # noqa: E402
from rtcldl.zspace.margins import loop_margins, stable_gain_interval  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# loop files; the sweep grids (examples/sweep_*.toml) are rtcldl sweep's (tests/test_sweep_run.py)
EXAMPLES = sorted(p for p in (ROOT / "examples").glob("*.toml") if not p.name.startswith("sweep_"))


def _bisect_limit(make, lo=0.0, hi=10.0):
    """Largest k with a stable loop, by bisection on the closed-loop poles (the slow, obvious way)."""
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if make(mid).stability().stable else (lo, mid)
    return lo


@pytest.mark.parametrize("d", [1, 2, 3])
def test_stable_gain_interval_matches_bisection(d):
    loop = ReflexLoop(integrator(d), 0.5, T=0)
    (lo, hi), = stable_gain_interval(loop)
    assert lo == pytest.approx(0.0, abs=1e-9)
    limit = _bisect_limit(lambda k: ReflexLoop(integrator(d), 0.5 * k, T=0))
    assert hi == pytest.approx(limit, rel=1e-6)
    if d == 1:
        assert hi == pytest.approx(4.0, rel=1e-9)  # z - 1 + 0.5 k: |1 - 0.5 k| < 1


def test_pure_delay_interval_is_symmetric_and_its_margins_meaningful():
    loop = ReflexLoop(delay(2), 0.5, T=0)  # z^2 + 0.5 k: stable for |k| < 2
    (lo, hi), = stable_gain_interval(loop)
    assert lo == pytest.approx(-2.0, rel=1e-6) and hi == pytest.approx(2.0, rel=1e-6)
    m = loop_margins(loop)
    assert m.gain_margin == pytest.approx(2.0, rel=1e-6) and m.meaningful  # stable for every gain below GM


def test_margins_of_the_line_follower_are_flagged_and_of_a_motor_are_not():
    lf = load_loop(ROOT / "examples" / "line_follower.toml")
    m = loop_margins(lf.loop)
    assert not m.meaningful and "stable gain interval" in m.reason
    motor = load_loop(ROOT / "examples" / "motor_tustin.toml")
    mm = loop_margins(motor.loop)
    (lo, hi), = stable_gain_interval(motor.loop)
    assert mm.meaningful and mm.gain_margin == pytest.approx(hi, rel=1e-3) and mm.phase_margin_deg > 0


def test_line_follower_file_is_the_derived_model():
    sim = pytest.importorskip("rtcldl.sim")
    from rtcldl.zspace import line_follower_loop

    lf = load_loop(ROOT / "examples" / "line_follower.toml")
    ref = line_follower_loop(sim.SimConfig())
    t = np.arange(60)
    a = control.impulse_response(lf.loop.T_R, t * lf.dt).outputs
    b = control.impulse_response(ref.T_R, t * lf.dt).outputs
    np.testing.assert_allclose(np.ravel(a), np.ravel(b), rtol=1e-9, atol=1e-12)


def test_continuous_plant_discretisation_methods_and_computational_delay():
    base = {"loop": {"dt": 0.1}, "plant": {"domain": "s", "num": [1.0], "den": [1.0, 1.0]}, "reflex": {"gain": 1.0}}
    for method in ("zoh", "tustin", "matched"):
        d = json.loads(json.dumps(base))
        d["plant"].update(method=method, delay=2)
        lf = parse_loop(d)
        ref = control.sample_system(control.tf([1.0], [1.0, 1.0]), 0.1, method=method) * control.tf(
            [1.0], [1.0, 0.0, 0.0], dt=0.1)
        w = np.linspace(0.1, 30.0, 7)
        np.testing.assert_allclose(control.frequency_response(lf.loop.q_r, w).complex.ravel(),
                                   control.frequency_response(ref, w).complex.ravel(), rtol=1e-9)


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d["loop"].pop("dt"), r"\[loop\] dt: missing"),
    (lambda d: d["loop"].update(dt=-1), r"\[loop\] dt: must be > 0"),
    (lambda d: d["plant"].update(method="euler"), r"\[plant\] method"),
    (lambda d: d["plant"].update(num="1"), r"\[plant\] num"),
    (lambda d: d["plant"].update(den=[0.0, 0.0]), r"\[plant\] den"),
    (lambda d: d["plant"].update(domain="w"), r"\[plant\] domain"),
    (lambda d: d["plant"].update(delay=-1), r"\[plant\] delay"),
    (lambda d: d["plant"].update(colour=1), r"\[plant\] unknown key"),
    (lambda d: d.update(extra={}), r"unknown table \[extra\]"),
    (lambda d: d.pop("reflex"), r"missing table \[reflex\]"),
    (lambda d: d["reflex"].update(num=[1.0]), r"\[reflex\] gain: give gain or num/den"),
    (lambda d: d.update(sweep={"delays": [1.5]}), r"\[sweep\] delays"),
    (lambda d: d["loop"].update(lag=2), r"\[loop\] lag"),
])
def test_bad_loop_files_name_the_key(mutate, key):
    d = {"loop": {"dt": 0.1}, "plant": {"domain": "s", "num": [1.0], "den": [1.0, 1.0, 0.0], "method": "zoh"},
         "reflex": {"gain": 1.0}}
    mutate(d)
    with pytest.raises(LoopFileError, match=key):
        parse_loop(d, where="f.toml: ")


def test_cli_loop_writes_margins_interval_figures_and_summary(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[loop]\ndt = 0.1\n[plant]\nnum = [1.0]\n[reflex]\ngain = 1.0\n')
    p = subprocess.run([sys.executable, "-m", "rtcldl.cli", "analyse", "--loop", str(bad)], capture_output=True,
                       text=True)
    assert p.returncode == 2 and "[plant] den: missing" in p.stderr
    out = tmp_path / "lf"
    p = subprocess.run([sys.executable, "-m", "rtcldl.cli", "analyse", "--loop",
                        str(ROOT / "examples" / "line_follower.toml"), "--out", str(out), "--json"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    assert data["stable"] and data["stable_gain_interval"][0][1] == pytest.approx(2.8453, rel=1e-3)
    assert data["margins"]["meaningful"] is False and data["learning_phase_condition"]["holds"] is True
    for png in ("bode.png", "nyquist.png", "root_locus.png", "sweep.png", "learning_phase.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    md = (out / "summary.md").read_text()
    assert "stable gain interval" in md and "gain margin" in md and "(root_locus.png)" in md
    assert json.loads((out / "loop.json").read_text())["sweep"]["delays"] == [0, 1, 2, 3]


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_every_example_parses(path):
    lf = load_loop(path)
    assert lf.loop.stability().stable


# ------------------------------------------------------------ identification
def test_arx_recovers_a_known_system_and_fir_its_impulse_response():
    rng = np.random.default_rng(0)
    u = rng.standard_normal(500)
    b, a = [0.0, 0.5, -0.2], [1.0, -1.2, 0.5]
    y = lfilter(b, a, u)
    m = fit_arx(u, y, na=2, nb=2, delay=1, dt=0.1)
    np.testing.assert_allclose(m.a, a, atol=1e-10)
    np.testing.assert_allclose(m.b, b, atol=1e-10)
    assert m.nrmse < 1e-10 and m.tf.dt == 0.1
    g = lfilter(b, a, np.eye(1, 40).ravel())
    f = fit_fir(u, lfilter(g, [1.0], u), n=39, delay=1)
    np.testing.assert_allclose(f.b[1:], g[1:], atol=1e-10)


def test_identification_rejects_bad_input():
    with pytest.raises(ValueError, match="same length"):
        fit_arx(np.ones(10), np.ones(11))
    with pytest.raises(ValueError, match="need at least"):
        fit_arx(np.ones(5), np.ones(5), na=2, nb=2)
    with pytest.raises(ValueError, match="finite"):
        fit_arx(np.r_[np.ones(50), np.nan], np.ones(51))


# ------------------------------------------------------------ loop_response and stability
def test_loop_response_is_T_R_impulse_and_normalises():
    loop = ReflexLoop(integrator(2), 0.5, T=3)
    h = loop_response(loop, 6)
    np.testing.assert_allclose(h, [0.0, 0.0, -1.0, -1.0, -0.5, 0.0], atol=1e-12)
    hd = loop_response(loop, normalise="dc")
    assert abs(hd.sum()) == pytest.approx(1.0) and hd[2] < 0
    auto = loop_response(loop)
    assert np.max(np.abs(auto[-3:])) < 1e-4 * np.max(np.abs(auto)) * 10
    with pytest.raises(ValueError, match="normalise"):
        loop_response(loop, normalise="peak")
    with pytest.raises(TypeError, match="model"):
        loop_response("loop")


def test_phase_condition_and_eta_bound_in_closed_form():
    # Q_R = z^-1, H_R = 0: -T_R = z^-1, lag 1: zero phase everywhere; M = -E[u u^T]
    loop = ReflexLoop(delay(1), 0.0, T=0)
    pc = phase_condition(loop, None, lag=1)
    assert pc.holds and pc.worst_deg < 1e-9
    assert not phase_condition(ReflexLoop(delay(2), 0.0, T=0), None, lag=1).holds
    rng = np.random.default_rng(1)
    u = rng.standard_normal((20000, 1))
    b = learning_rate_bound(np.array([0.0, -1.0]), u, rng.standard_normal(20000), lag=1)
    assert b.sign_ok and b.eta_max == pytest.approx(2.0 * u.shape[0] / np.sum(u[:-1, 0] ** 2), rel=1e-9)
    b2 = learning_rate_bound(np.array([0.0, 0.0, -1.0]), u, np.zeros(20000), lag=1)  # delay 2 > lag, white u
    assert b2.eigenvalues.real.max() == pytest.approx(0.0, abs=0.03)


def test_stability_rows_on_a_reduced_sweep():
    sys.path.insert(0, str(ROOT))
    from analysis.stability import check_stability

    res, data = check_stability(quick=True)
    r = {x.key: x for x in res}
    assert all(x.kind == "check" for x in res)
    assert r["9-phase"].passed and r["9-eta"].passed, r["9-eta"].note
    assert r["9-sign"].passed, r["9-sign"].note
    grow = [x for x in data["rows"] if x["judged"] and x["predicted_rate"] > 0]
    assert grow and all(x["measured_rate"] > 0 for x in grow)  # T_R = 1 diverges where predicted


# ------------------------------------------------------------ the paper's equation numbers
def test_equation_numbers_match_the_paper_as_it_compiles():
    sys.path.insert(0, str(ROOT))
    from analysis.paper import EQUATIONS, check_numbering, number_equations

    fake = (r"\begin{document}\begin{align}a\\b\end{align}\begin{align}\begin{array}{l}x\\y\end{array}"
            r"\end{align}\begin{equation}q\nonumber\end{equation}\begin{equation}c\end{equation}")
    assert number_equations(fake) == ["a", "b", r"\begin{array}{l}xy\end{array}", "c"]
    tex = next((p for p in (Path("/work/shared/paper.tex"), ROOT / "paper.tex") if p.is_file()), None)
    if tex is None:
        pytest.skip("the paper's LaTeX source is not available here")
    assert check_numbering(tex.read_text()) == []
    assert "2|E|" in EQUATIONS[3][0] and "2|E|" in EQUATIONS[5][0] and "2|E|" in EQUATIONS[14][0]

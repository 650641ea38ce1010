"""Unit tests of rtcldl.zspace: loop models, stability, responses, error filter, plots."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

control = pytest.importorskip("control")
from scipy.signal import lfilter  # noqa: E402

from rtcldl.zspace import (  # noqa: E402
    ReflexLoop,
    as_tf,
    delay,
    design_error_filter,
    integrator,
    line_follower_loop,
    z_operator,
)
from rtcldl.zspace.models import tf_coefficients  # noqa: E402


def pulse(n, at=0):
    u = np.zeros(n)
    u[at] = 1.0
    return u


# --------------------------------------------------------------------- T_R
@pytest.mark.parametrize("k,h", [(1.0, 0.5), (0.3, 1.9), (2.0, 0.1)])
def test_T_R_integrator_matches_hand_recurrence_and_lfilter(k, h):
    # Q = k/(z-1): S[t] = S[t-1] + k x[t-1]; E = -S; x = h E + a_p
    # => E[t] = (1 - h k) E[t-1] - k a_p[t-1]
    n = 40
    a_p = np.random.default_rng(1).normal(size=n)
    e = np.zeros(n)
    for t in range(1, n):
        e[t] = (1.0 - h * k) * e[t - 1] - k * a_p[t - 1]
    loop = ReflexLoop(integrator(delay=1, gain=k), h)
    got = loop.closed_loop_error(np.zeros(n), a_p).y
    np.testing.assert_allclose(got, e, rtol=0, atol=1e-12)
    b, a = tf_coefficients(loop.T_R)
    np.testing.assert_allclose(lfilter(b, a, a_p), e, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lfilter([0.0, -k], [1.0, -(1.0 - h * k)], pulse(n)),
                               loop.impulse_response(n).y, atol=1e-12)


def test_T_R_pure_delay_and_disturbance_delay():
    # Q = z^-2, H = h: E[t] = -h E[t-2] - x_ext[t-2], x_ext = D[t-T] + a_p
    h, T, n = 0.7, 3, 30
    loop = ReflexLoop(delay(2), h, T=T)
    rng = np.random.default_rng(2)
    d, a_p = rng.normal(size=n), rng.normal(size=n)
    e = np.zeros(n)
    for t in range(n):
        x = lambda s: (d[s - T] if s - T >= 0 else 0.0) + a_p[s]  # noqa: E731
        e[t] = (-h * e[t - 2] - x(t - 2)) if t >= 2 else 0.0
    np.testing.assert_allclose(loop.closed_loop_error(d, a_p).y, e, atol=1e-12)
    # T_R = -feedback(Q, H) exactly as DESIGN §6 says
    ref = -control.feedback(delay(2), control.tf(h, 1, dt=1.0))
    np.testing.assert_allclose(loop.impulse_response(n).y,
                               control.forced_response(ref, np.arange(n), pulse(n)).outputs, atol=1e-12)


def test_setpoint_response_is_sensitivity():
    loop = ReflexLoop(integrator(1, gain=0.5), 1.0)
    step = loop.step_response(20, "setpoint").y
    # S = 1/(1 + H Q) = (z-1)/(z - 0.5): E[t] = 0.5 E[t-1] + s[t] - s[t-1]
    np.testing.assert_allclose(step, 0.5 ** np.arange(20), atol=1e-12)


def test_z_operator_and_delay():
    z = z_operator(0.1)
    assert z.dt == 0.1
    np.testing.assert_allclose(tf_coefficients(1 / z)[0], [0.0, 1.0])
    np.testing.assert_allclose(tf_coefficients(delay(3, dt=0.1, gain=2.0))[0], [0, 0, 0, 2.0])


# ---------------------------------------------------------------- stability
@pytest.mark.parametrize("q,h,stable", [
    (("delay", 2), 0.99, True), (("delay", 2), 1.01, False),
    (("int", 1), 1.99, True), (("int", 1), 2.01, False), (("int", 1), -0.01, False),
    (("int", 2), 0.99, True), (("int", 2), 1.01, False),
])
def test_stability_detection_near_the_limit(q, h, stable):
    sys = delay(q[1]) if q[0] == "delay" else integrator(q[1])
    s = ReflexLoop(sys, h).stability()
    assert s.stable is stable
    assert (s.margin > 0) is stable
    assert s.spectral_radius == pytest.approx(np.max(np.abs(s.poles)))


def test_stability_sees_a_cancelled_unstable_pole():
    # Q = 1/(z-2) and H = (z-2)/z: the loop gain 1/z hides the unstable plant pole.
    q = control.tf([1.0], [1.0, -2.0], dt=1.0)
    h = control.tf([1.0, -2.0], [1.0, 0.0], dt=1.0)
    loop = ReflexLoop(q, h)
    assert not loop.stability().stable
    assert np.any(np.isclose(loop.poles(), 2.0))


def test_unstable_loop_diverges_in_time():
    loop = ReflexLoop(delay(1), 1.2)
    y = loop.impulse_response(60).y
    assert abs(y[-1]) > 1e3 and not loop.stability().stable


# ---------------------------------------------------------- gains, frequency
def test_dc_gains():
    k, h = 0.4, 0.8
    loop = ReflexLoop(integrator(1, gain=k), h)
    assert loop.dc_gain() == pytest.approx(-1.0 / h)
    assert loop.dc_gain("setpoint") == pytest.approx(0.0, abs=1e-12)
    assert np.isinf(loop.dc_gain("Q_R"))
    assert ReflexLoop(delay(1), 0.5).dc_gain() == pytest.approx(-1.0 / 1.5)


def test_frequency_response_matches_direct_evaluation():
    loop = ReflexLoop(delay(2, dt=0.05), 0.6, dt=0.05)
    w = np.array([0.5, 3.0, 20.0, np.pi / 0.05])
    fr = loop.frequency_response(w)
    zz = np.exp(1j * w * 0.05)
    h = -(zz ** -2) / (1 + 0.6 * zz ** -2)
    np.testing.assert_allclose(fr.magnitude, np.abs(h), rtol=1e-12)
    np.testing.assert_allclose(np.exp(1j * fr.phase), h / np.abs(h), atol=1e-12)


# ----------------------------------------------------------- error filter
def test_error_filter_impulse_response_integrator_loop():
    k, h, n = 0.5, 1.0, 25
    p = 1.0 - h * k  # closed-loop pole
    loop = ReflexLoop(integrator(1, gain=k), h)
    # -T_R = k z^-1 / (1 - p z^-1); strip the delay, DC gain k/(1-p) = 1/h
    f = design_error_filter(loop)
    assert f.delay_removed == 1
    assert f.scale == pytest.approx(1.0 / h)
    assert f.dc_gain == pytest.approx(1.0)
    np.testing.assert_allclose(f.impulse_response(n).y, h * k * p ** np.arange(n), atol=1e-12)
    raw = design_error_filter(loop, normalise="none", strip_delay=False)
    np.testing.assert_allclose(raw.impulse_response(n).y, np.r_[0.0, k * p ** np.arange(n - 1)], atol=1e-12)
    # the SOS and (b, a) forms are the same filter
    np.testing.assert_allclose(lfilter(f.b, f.a, pulse(n)), f.impulse_response(n).y, atol=1e-12)
    # and the filter equals -T_R advanced by its delay, per python-control
    tr = -loop.impulse_response(n + 1).y[1:] * h
    np.testing.assert_allclose(f.impulse_response(n).y, tr, atol=1e-12)


def test_error_filter_peak_normalisation_and_sign():
    loop = ReflexLoop(delay(1, gain=-2.0), -0.25)  # a plant with negative gain
    f = design_error_filter(loop, normalise="peak")
    w = np.linspace(0, np.pi, 4097)
    zinv = np.exp(-1j * w)
    mag = np.abs(np.polyval(f.b[::-1], zinv) / np.polyval(f.a[::-1], zinv))
    assert mag.max() == pytest.approx(1.0, rel=1e-6)
    # -T_R(1) = Q(1)/(1+HQ(1)) = -2/1.5 < 0: the sign is kept, only |.| is normalised
    assert design_error_filter(loop).dc_gain == pytest.approx(-1.0)


def test_error_filter_rejects_unstable_and_bad_arguments():
    with pytest.raises(ValueError, match="model"):
        design_error_filter(ReflexLoop(delay(1), 1.5))
    with pytest.raises(ValueError, match="normalise"):
        design_error_filter(ReflexLoop(delay(1), 0.5), normalise="rms")
    with pytest.raises(TypeError, match="model"):
        design_error_filter([1.0, 2.0])
    with pytest.raises(ValueError, match="model"):  # H = 0: T_R = -Q keeps the integrator
        design_error_filter(ReflexLoop(integrator(1), 0.0))


# ------------------------------------------------------------- validation
def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="dt"):
        ReflexLoop(0.5, 0.5)
    with pytest.raises(ValueError, match="dt"):
        ReflexLoop(delay(1), 0.5, dt=0.1)
    with pytest.raises(TypeError, match="T"):
        ReflexLoop(delay(1), 0.5, T=1.5)
    with pytest.raises(ValueError, match="T"):
        ReflexLoop(delay(1), 0.5, T=-1)
    with pytest.raises(TypeError, match="h_r"):
        ReflexLoop(delay(1), "strong")
    with pytest.raises(ValueError, match="h_r"):
        ReflexLoop(delay(1), control.tf([1.0], [1.0, 1.0]))  # continuous time
    with pytest.raises(ValueError, match="ill-posed"):
        ReflexLoop(delay(0), -1.0)
    with pytest.raises(ValueError, match="a_p"):
        ReflexLoop(delay(1), 0.5).closed_loop_error(np.zeros(5), np.zeros(4))
    with pytest.raises(ValueError, match="which"):
        ReflexLoop(delay(1), 0.5).response("nope")
    with pytest.raises(ValueError, match="n"):
        delay(-1)
    with pytest.raises(ValueError, match="dt"):
        as_tf(2.0, dt=-1.0)


# ------------------------------------------------------------ line follower
def _unicycle_q_r_impulse(cfg, k_e, n):
    # Exact linearised unicycle with speeds held for dt: the ZOH discretisation.
    psi = y = 0.0
    out = np.zeros(n)
    for t in range(n):
        out[t] = k_e * (y + cfg.error_ahead * psi)
        x = 1.0 if t == 0 else 0.0  # half steering difference (cm/s)
        d = 2.0 * x
        y += cfg.v0 * (cfg.dt * psi + 0.5 * cfg.dt ** 2 * d / cfg.wheel_base)
        psi += cfg.dt * d / cfg.wheel_base
    return out


@pytest.mark.parametrize("changes", [{}, {"dt": 0.02, "wheel_base": 13.0, "v0": 25.0, "error_ahead": 6.0}])
def test_line_follower_q_r_is_read_from_config(changes):
    base = dict(dt=0.05, v0=40.0, alpha=200.0, beta=100.0, wheel_base=10.0, error_ahead=4.0,
                error_half_spacing=1.0)
    base.update(changes)
    cfg = SimpleNamespace(**base, error_slope=lambda: 0.09)
    m = line_follower_loop(cfg)
    n = 30
    np.testing.assert_allclose(m.loop.impulse_response(n, "Q_R").y, _unicycle_q_r_impulse(cfg, 0.09, n),
                               rtol=1e-9, atol=1e-12)
    assert m.k_e_source == "SimConfig.error_slope()"
    assert m.dt == cfg.dt and m.loop.dt == cfg.dt
    assert m.h_r.num[0][0][0] / m.h_r.den[0][0][0] == pytest.approx(cfg.alpha)
    # an integrating plant under a P reflex: dE/dx -> -1/alpha at DC
    assert m.loop.dc_gain() == pytest.approx(-1.0 / cfg.alpha, rel=1e-9)
    np.testing.assert_allclose(m.T_R_action.num[0][0], cfg.beta * np.asarray(m.T_R.num[0][0]))


def test_line_follower_from_sim_config_if_available():
    config = pytest.importorskip("rtcldl.sim.config")
    cfg = config.SimConfig()
    m = line_follower_loop(cfg)
    assert m.k_e > 0 and m.loop.dt == cfg.dt
    assert m.loop.stability().stable  # the default reflex must be stable
    assert line_follower_loop(cfg.replace(dt=2 * cfg.dt)).loop.dt == 2 * cfg.dt


def test_line_follower_rejects_incomplete_config():
    with pytest.raises(TypeError, match="wheel_base"):
        line_follower_loop(SimpleNamespace(dt=0.05, v0=40.0, alpha=1.0, beta=1.0))


# ------------------------------------------------------------------- plots
def test_plots_write_png(tmp_path):
    from rtcldl.zspace.plots import bode_plot, pole_zero_plot

    loop = ReflexLoop(integrator(2), 0.5, T=3)
    for fn, name in ((bode_plot, "bode.png"), (pole_zero_plot, "pz.png")):
        path = fn([loop.T_R, loop.q_r], tmp_path / name, labels=["T_R", "Q_R"])
        with open(path, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="labels"):
        bode_plot([loop.T_R], tmp_path / "x.png", labels=["a", "b"])


# ------------------------------------------------------------ lazy imports
@pytest.mark.parametrize("stmt", ["import rtcldl", "import rtcldl.zspace"])
def test_import_does_not_pull_in_control(stmt):
    code = f"{stmt}; import sys; assert 'control' not in sys.modules, 'control imported'; " \
           f"assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_error_slope_continuum_fallback_close_to_the_raster():
    # Without error_slope() the continuum sensor model is used; it must agree with
    # the simulation's raster measurement to a few per cent.
    config = pytest.importorskip("rtcldl.sim.config")
    from rtcldl.zspace.linefollower import error_slope_from_config

    cfg = config.SimConfig()
    fields = {k: getattr(cfg, k) for k in ("line_width", "blur_sigma", "sensor_sigma", "error_gain",
                                           "error_half_spacing")}
    k_cont, source = error_slope_from_config(SimpleNamespace(**fields))
    assert source.startswith("continuum")
    assert k_cont == pytest.approx(cfg.error_slope(), rel=0.05)


def _readme_example() -> str:
    """The first Python block of the README's "Analyse your reflex loop" section (tested as written)."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = text.split("## Analyse your reflex loop", 1)[1]
    return section.split("```python", 1)[1].split("```", 1)[0]


def test_readme_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(_readme_example(), "README", "exec"), ns)
    assert ns["loop"].stability().stable and ns["loop"].dc_gain() == pytest.approx(-2.0)
    np.testing.assert_allclose(ns["h"][:5], [0.0, 0.0, -1.0, -1.0, -0.5], atol=1e-12)
    assert ns["h"].size == 29 and ns["learner"].error_filter is None
    p = np.zeros(1)
    ns["learner"].step(p, 0.1)  # the gradient-following learner runs
    assert "Stability(" in capsys.readouterr().out

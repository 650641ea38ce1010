"""The measured loop response and the gradient-following learner on the paper preset."""
import numpy as np
import pytest

from rtcldl.cli import main
from rtcldl.sim import SimConfig
from rtcldl.sim.learner_config import LearnerConfig
from rtcldl.sim.loopresponse import measured_loop_response
from rtcldl.sim.trial import make_learner, run_trial
from rtcldl.sim.world import World

PAPER = SimConfig.preset("paper")


def test_delay_shows_as_leading_zeros():
    # the action of tick t first moves the world at the step after it (h[0] = 0);
    # the paper preset's one tick of actuation delay adds one more zero
    h0 = measured_loop_response(SimConfig.preset("default"), 20, normalise="none")
    h1 = measured_loop_response(PAPER, 20, normalise="none")
    assert h0[0] == 0.0 and h0[1] < -0.1
    assert h1[0] == 0.0 and h1[1] == 0.0 and h1[2] < -0.05


def test_dc_gain_is_the_reflex_balance():
    # a step of A_P settles where alpha E + beta A_P = 0 (P reflex, straight line):
    # sum h = -beta / alpha
    h = measured_loop_response(PAPER, 200, normalise="none")
    assert np.sum(h) == pytest.approx(-PAPER.beta / PAPER.alpha, rel=0.01)
    hn = measured_loop_response(PAPER, 200)
    assert np.sum(hn) == pytest.approx(-1.0, rel=1e-12)
    np.testing.assert_allclose(hn, h / abs(np.sum(h)), rtol=1e-12)


def test_response_is_linear_in_the_pulse():
    a = measured_loop_response(PAPER, 60, pulse=1e-3, normalise="none")
    b = measured_loop_response(PAPER, 60, pulse=4e-3, normalise="none")
    np.testing.assert_allclose(a, b, atol=2e-3 * np.max(np.abs(a)))


@pytest.mark.parametrize("kw, name", [({"n": 1}, "n"), ({"pulse": 0.0}, "pulse"),
                                      ({"warmup": -1}, "warmup"), ({"normalise": "x"}, "normalise")])
def test_bad_arguments(kw, name):
    with pytest.raises(ValueError, match=name):
        measured_loop_response(PAPER, **kw)


def test_learner_config_checks():
    with pytest.raises(ValueError, match="loop_response"):
        LearnerConfig(loop_response="model")
    with pytest.raises(ValueError, match="loop_response_len"):
        LearnerConfig(loop_response="measured", loop_response_len=1)
    lc = LearnerConfig(loop_response="measured")
    with pytest.raises(ValueError, match="sim_config"):
        make_learner(8, 1e-2, 0, lc)
    with pytest.raises(ValueError, match="lag 0 or 1"):
        make_learner(8, 1e-2, 0, LearnerConfig(loop_response="measured", lag=3), sim_config=PAPER)


def test_gradient_learner_keeps_the_line_where_the_paper_rule_loses_it():
    # reduced run (seed 1, 2500 steps of wavy): the paper's T_R = 1 grows an
    # oscillation and loses the line near step 960; the gradient learner holds it and
    # brings the tail RMS well under the reflex's
    steps, seed = 2500, 1
    reflex = run_trial(World(PAPER, track="wavy", seed=seed), None, steps)
    plain = run_trial(World(PAPER, track="wavy", seed=seed),
                      make_learner(8, 1e-2, seed, LearnerConfig(), sim_config=PAPER), steps)
    grad = run_trial(World(PAPER, track="wavy", seed=seed),
                     make_learner(8, 1e-2, seed, LearnerConfig(loop_response="measured"),
                                  sim_config=PAPER), steps)
    assert not reflex.lost_line
    assert plain.lost_line
    assert not grad.lost_line and not grad.diverged
    assert grad.tail_rms_error < 0.5 * reflex.tail_rms_error


def test_cli_flag(capsys):
    import json

    assert main(["sim", "--preset", "paper", "--loop-response", "measured", "--steps", "600",
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["loop_response"] == "measured" and not d["lost_line"]
    assert d["tail_rms_error"] < d["reflex_tail_rms_error"]


def test_pid_controller_1_0_0_is_the_reflex_bit_for_bit():
    from rtcldl.sim.controllers import PID

    a = measured_loop_response(PAPER, 40, normalise="none")
    b = measured_loop_response(PAPER, 40, normalise="none", controller=PID(1.0, 0.0, 0.0, dt=PAPER.dt))
    np.testing.assert_array_equal(a, b)


def test_integral_action_rejects_a_constant_action_and_l1_l2_normalise():
    # with ki > 0 a step of A_P is integrated away: the DC gain is ~0 (the "dc"
    # normalisation is meaningless there), so "l1" scales by sum |h|
    from rtcldl.sim.controllers import PID

    pid = PID(0.75, 10.0, 0.07, dt=PAPER.dt)
    h = measured_loop_response(PAPER, 150, normalise="none", controller=pid)
    assert abs(np.sum(h)) < 1e-3 * np.sum(np.abs(h))
    hl = measured_loop_response(PAPER, 150, normalise="l1", controller=pid)
    assert np.sum(np.abs(hl)) == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(hl, h / np.sum(np.abs(h)), rtol=1e-12)
    # unit energy (the PID arm's choice): sum h^2 = 1, the same direction
    h2 = measured_loop_response(PAPER, 150, normalise="l2", controller=pid)
    assert np.sum(h2 * h2) == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(h2, h / np.sqrt(np.sum(h * h)), rtol=1e-12)
    # the PID's ringing spreads h: l1 shrinks it several times more than unit energy does
    assert np.sum(np.abs(h)) / np.sqrt(np.sum(h * h)) > 4
    assert pid.integral == 0.0  # left reset
    with pytest.raises(TypeError, match="controller"):
        measured_loop_response(PAPER, 20, controller=(1.0, 0.0, 0.0))


def test_gradient_learner_on_top_of_a_pid_reflex_beats_the_pid_alone():
    # reduced run (twisty, 3000 steps, seed 0) with the best PID of the paper preset's
    # grid: learning through the PID loop's own response cuts the PID's tail RMS
    # (measured 0.875x; over 8000 steps, seeds 0-2: 0.80-0.86x on twisty)
    from rtcldl.sim.controllers import PID

    pid = PID(0.75, 10.0, 0.07, dt=PAPER.dt)
    h = measured_loop_response(PAPER, 150, normalise="l1", controller=pid)
    alone = run_trial(World(PAPER, track="twisty", seed=0), None, 3000, controller=pid)
    learner = make_learner(PAPER.n_predictors, 0.1, 0, LearnerConfig(), sim_config=PAPER, loop_response=h)
    both = run_trial(World(PAPER, track="twisty", seed=0), learner, 3000, controller=pid)
    assert not alone.lost_line and not both.lost_line and not both.diverged
    assert both.tail_rms_error < 0.93 * alone.tail_rms_error

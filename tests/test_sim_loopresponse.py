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

"""Trials, learning in the loop, and the paper's metrics (reduced versions of the claims)."""
import math

import numpy as np
import pytest

from rtcldl.sim.config import LearnerConfig, SimConfig
from rtcldl.sim.metrics import mean_abs, moving_average, rms, success_step
from rtcldl.sim.track import BUILTIN_TRACKS, Track
from rtcldl.sim.trial import make_learner, run_trial, trial
from rtcldl.sim.world import World


def test_same_seed_gives_an_identical_trial():
    a = trial("wavy", "learn", 1e-2, steps=1500, seed=7)
    b = trial("wavy", "learn", 1e-2, steps=1500, seed=7)
    c = trial("wavy", "learn", 1e-2, steps=1500, seed=8)
    for name in ("error", "action", "pose", "v_left", "v_right", "weight_distance", "first_layer"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert not np.array_equal(a.error, c.error)
    assert not np.array_equal(a.first_layer, c.first_layer)


@pytest.mark.parametrize("name", BUILTIN_TRACKS)
def test_reflex_follows_every_builtin_track_for_5000_steps(name):
    r = trial(name, "reflex", steps=5000, seed=0)
    assert not r.lost_line and r.steps_run == 5000
    assert np.all(r.action == 0.0)
    # it really went round (several laps), close to the line all the way
    tr = Track.builtin(name)
    travelled = np.hypot(*np.diff(r.pose[:, :2], axis=0).T).sum()
    assert travelled > 3 * tr.length
    assert tr.distance(r.pose[:, :2]).max() < 8.0  # the axle trails the sensors in bends
    # and no reflex-only trial meets the success condition against itself
    assert r.success_step(r.mean_abs_error) is None


def test_dynamic_engine_reflex_follows_the_default_track():
    r = trial("wavy", "reflex", steps=2000, engine="dynamic")
    assert not r.lost_line and r.steps_run == 2000


def test_short_learning_run_reduces_the_error():
    ref = trial("wavy", "reflex", steps=2500, seed=1)
    lrn = trial("wavy", "learn", 1e-2, steps=2500, seed=1)
    assert not lrn.lost_line and not lrn.diverged
    assert rms(lrn.error[-800:]) < 0.3 * rms(ref.error[-800:])
    assert lrn.success_step(ref.mean_abs_error) is not None
    assert np.abs(lrn.action).mean() > 0.01  # the network took over part of the steering
    assert lrn.weight_distance[-1, -1] > lrn.weight_distance[0, -1] > 0


def test_untrained_network_starts_as_a_reflex_robot():
    ref = trial("wavy", "reflex", steps=300, seed=2)
    zero = trial("wavy", "learn", 0.0, steps=300, seed=2)
    assert np.all(zero.action == 0.0)
    assert np.array_equal(ref.error, zero.error)


def test_reduced_claims_on_every_track_and_across_learning_rates():
    """eta = 1e-2 stays under 30 % of the reflex on every track; RMS falls with eta."""
    for name in BUILTIN_TRACKS:
        ref = trial(name, "reflex", steps=4000, seed=0)
        lrn = trial(name, "learn", 1e-2, steps=4000, seed=0)
        assert lrn.rms_error <= 0.3 * ref.rms_error, name
    rmss = [trial("wavy", "learn", eta, steps=3000, seed=0).rms_error for eta in (1e-4, 1e-3, 1e-1)]
    assert rmss[0] > rmss[1] > rmss[2]


def test_frozen_network_improves_an_unseen_track_without_changing():
    cfg = SimConfig()
    learner = make_learner(cfg.n_predictors, 1e-2, 0)
    run_trial(World(cfg, track="wavy"), learner, 3000)
    learner.learning = False
    learner.reset()
    w_before = [w.copy() for w in learner.network.weights]
    frozen = run_trial(World(cfg, track="twisty"), learner, 3000)
    ref = trial("twisty", "reflex", steps=3000)
    for a, b in zip(w_before, learner.network.weights):
        assert np.array_equal(a, b)
    assert frozen.rms_error < 0.5 * ref.rms_error


def test_trial_csv_has_the_documented_columns(tmp_path):
    import csv

    r = trial("wavy", "learn", 1e-2, steps=50, record_every=5)
    p = tmp_path / "t.csv"
    r.write_csv(p, 0.05)
    rows = list(csv.reader(open(p)))
    assert rows[0] == ["step", "t_s", "x_cm", "y_cm", "heading_rad", "E", "A_P", "v_left",
                       "v_right", "wd_0", "wd_1", "wd_2"]
    assert len(rows) == 51
    assert rows[1][9] == "" and rows[5][9] != ""  # first recorded after step 4
    assert float(rows[10][5]) == pytest.approx(r.error[9], rel=1e-5)


def test_learner_config_and_run_trial_validation():
    with pytest.raises(ValueError, match="learning_rate"):
        make_learner(8, -1.0, 0)
    with pytest.raises(ValueError, match="mode"):
        trial(mode="dream")
    w = World(SimConfig(), track="wavy")
    with pytest.raises(ValueError, match="steps"):
        run_trial(w, None, 0)
    with pytest.raises(TypeError, match="world"):
        run_trial("wavy", None, 10)
    lc = LearnerConfig()
    assert lc.layer_sizes == (12, 6, 1) and lc.n_filters == 5 and lc.q == 0.51
    learner = make_learner(8, 1e-2, 0, lc)
    assert learner.network.n_inputs == 40


# ------------------------------------------------------------------------- metrics
def test_moving_average_matches_naive():
    x = np.random.default_rng(0).normal(size=300)
    ma = moving_average(x, 25)
    naive = np.array([x[k:k + 25].mean() for k in range(300 - 24)])
    np.testing.assert_allclose(ma, naive, atol=1e-12)
    assert moving_average(x[:10], 25).size == 0


def test_success_step_definition():
    ref = 0.02
    e = np.full(1000, 0.02)
    e[400:] = 0.0  # the error vanishes from step 400
    # the moving average over 100 steps holds k reflex-level values: 0.02 * k / 100 <= 0.005
    # first when k = 25, i.e. for the window ending at step 474; it stays low from there
    assert success_step(e, ref) == 474
    assert success_step(e[:573], ref) is None  # too short to hold for 100 steps
    assert success_step(e[:574], ref) == 474
    e2 = e.copy()
    e2[550] = 1.0  # a spike breaks the stretch; success restarts after it leaves the window
    assert success_step(e2, ref) == 650
    assert success_step(np.full(1000, 0.02), ref) is None
    with pytest.raises(ValueError, match="reflex_mean_abs"):
        success_step(e, 0.0)
    with pytest.raises(ValueError, match="error"):
        success_step(np.zeros((3, 3)), 0.1)


def test_rms_and_mean_abs():
    assert rms([3.0, -4.0]) == pytest.approx(np.sqrt(12.5))
    assert mean_abs([3.0, -4.0]) == 3.5
    assert np.isnan(rms([]))


def naive_band_shares(x, edges):
    """A plain twin of band_shares: the mean square of each band's part of the tail, split
    by an FFT mask (no Parseval weights), over the tail's mean square."""
    x = np.asarray(x, dtype=float)
    x = x[len(x) // 2:]
    X = np.fft.fft(x)
    f = np.abs(np.fft.fftfreq(len(x)))
    out = []
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        m = (f >= lo) & ((f < hi) if i < len(edges) - 2 else (f <= hi))
        part = np.fft.ifft(np.where(m, X, 0)).real
        out.append(np.mean(part ** 2) / np.mean(x ** 2))
    return out


def test_band_shares_split_the_tail_mean_square_by_frequency():
    from rtcldl.sim.metrics import BANDS, band_shares

    rng = np.random.default_rng(0)
    t = np.arange(4000)
    x = 0.3 + np.sin(2 * np.pi * 0.09 * t) + 0.5 * rng.normal(size=t.size)
    s = band_shares(x)
    assert len(s) == len(BANDS) - 1 and sum(s) == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(s, naive_band_shares(x, BANDS), rtol=1e-9, atol=1e-12)
    assert s[2] == max(s)  # the 0.09-cycle sinusoid sits in the 0.05-0.15 band
    # only the tail counts; odd lengths and the last band's upper edge are covered
    y = np.concatenate([np.full(2000, 5.0), np.cos(np.pi * np.arange(2000))])  # Nyquist, even length
    np.testing.assert_allclose(band_shares(y), [0, 0, 0, 1], atol=1e-12)
    z = rng.normal(size=3001)  # odd length: the tail is the last 1501 samples
    np.testing.assert_allclose(band_shares(z), naive_band_shares(z[1500:].tolist() * 2, BANDS), rtol=1e-9)
    assert all(math.isnan(v) for v in band_shares(np.zeros(10)))
    for bad in ((0.0,), (0.0, 0.3, 0.2), (0.0, 0.6)):
        with pytest.raises(ValueError, match="edges"):
            band_shares(x, bad)
    with pytest.raises(ValueError, match="fraction"):
        band_shares(x, fraction=0)

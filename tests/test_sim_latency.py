"""The actuator inside World.step (delay, motor lag), the PID baseline and the metrics that
cannot flatter (tail RMS, success on the line, lost trials)."""
import math

import numpy as np
import pytest

from rtcldl.sim import PID, SimConfig, Track, World, run_trial, success_step, tail_rms
from rtcldl.sim.metrics import sensor_midpoints


def _poses(config, turn_at, n=8):
    """Poses after each of n calls: (40, 40) cm/s, but a turn (30, 50) at call ``turn_at``."""
    w = World(config, track=Track.straight())
    w.place(100.0, 0.0, 0.0)
    out = []
    for k in range(n):
        w.step(*((30.0, 50.0) if k == turn_at else (40.0, 40.0)))
        out.append(w.pose)
    return np.array(out), w


@pytest.mark.parametrize("delay, tau", [(0, 0.0), (1, 0.0), (3, 0.0), (1, 0.04), (2, 0.1)])
def test_a_command_shows_in_the_pose_exactly_delay_ticks_later(delay, tau):
    cfg = SimConfig(noise_std=0.0, actuation_delay=delay, motor_time_constant=tau)
    k = 2
    turned, _ = _poses(cfg, turn_at=k)
    straight, _ = _poses(cfg, turn_at=-1)
    # identical through call k + delay - 1 (the turn is still in flight), different after call k + delay
    np.testing.assert_array_equal(turned[:k + delay], straight[:k + delay])
    assert turned[k + delay, 2] > straight[k + delay, 2] + 1e-6  # V_R > V_L turns left


def test_delay_and_lag_values_match_the_documented_recursion():
    tau, dt = 0.04, 1.0 / 30.0
    cfg = SimConfig(noise_std=0.0, actuation_delay=1, motor_time_constant=tau, dt=dt)
    w = World(cfg, track=Track.straight())
    w.place(100.0, 0.0, 0.0)
    a = 1.0 - math.exp(-dt / tau)
    w.step(40.0, 40.0)
    assert w.wheel_state == (0.0, 0.0) and w.pose[0] == 100.0  # the rest command in flight
    w.step(40.0, 40.0)
    assert w.wheel_state == pytest.approx((a * 40.0, a * 40.0), rel=1e-15)
    assert w.pose[0] == pytest.approx(100.0 + a * 40.0 * dt, rel=1e-12)
    w.step(40.0, 40.0)
    wl = a * 40.0 + a * (40.0 - a * 40.0)
    assert w.wheel_state[0] == pytest.approx(wl, rel=1e-15)
    w.place(100.0, 0.0, 0.0)  # place: at rest, nothing in flight
    w.step(40.0, 40.0)
    assert w.wheel_state == (0.0, 0.0)


def test_presets():
    assert SimConfig.preset() == SimConfig() and SimConfig().actuation_delay == 0
    p = SimConfig.preset("paper")
    assert p.actuation_delay >= 1 and p.motor_time_constant > 0 and p.alpha == 200 and p.v0 == 40
    assert SimConfig.preset("paper", noise_std=0.0).noise_std == 0.0
    with pytest.raises(ValueError, match="name"):
        SimConfig.preset("nope")
    with pytest.raises(ValueError, match="actuation_delay"):
        SimConfig(actuation_delay=-1)
    with pytest.raises(ValueError, match="motor_time_constant"):
        SimConfig(motor_time_constant=-0.1)


def test_pid_against_a_hand_computed_step():
    pid = PID(kp=2.0, ki=10.0, kd=0.1, dt=0.05)
    out = [pid.step(e) for e in (0.0, 0.0, 1.0, 1.0, 0.5)]
    # t=2: 2*1 + 10*(0.05*1) + 0.1*(1-0)/0.05 = 2 + 0.5 + 2 = 4.5
    # t=3: 2*1 + 10*0.10 + 0 = 3;  t=4: 2*0.5 + 10*0.125 + 0.1*(-0.5)/0.05 = 1 + 1.25 - 1 = 1.25
    assert out == pytest.approx([0.0, 0.0, 4.5, 3.0, 1.25], abs=1e-12)
    pid.reset()
    assert pid.step(1.0) == pytest.approx(2.0 + 0.5)  # no derivative kick after a reset
    with pytest.raises(ValueError, match="ki"):
        PID(ki=math.nan)
    with pytest.raises(TypeError, match="kp"):
        PID(kp="1")


def test_pid_drives_the_world_and_kp1_is_the_reflex():
    cfg = SimConfig.preset("paper")
    a = run_trial(World(cfg, track="oval", seed=2), None, 300)
    b = run_trial(World(cfg, track="oval", seed=2), None, 300, controller=PID(1.0, 0.0, 0.0, cfg.dt))
    assert b.mode == "pid"
    np.testing.assert_array_equal(a.error, b.error)
    c = run_trial(World(cfg, track="oval", seed=2), None, 300, controller=PID(1.0, 5.0, 0.04, cfg.dt))
    assert not np.array_equal(a.error, c.error)


def test_tail_rms_and_line_distance():
    assert tail_rms([10.0, 10.0, 1.0, -1.0]) == 1.0
    assert tail_rms([3.0, 1.0, 1.0]) == 1.0  # the last ceil(n/2) samples
    cfg = SimConfig(noise_std=0.0)
    r = run_trial(World(cfg, track=Track.straight()), None, 50)
    np.testing.assert_allclose(r.line_distance, 0.0, atol=1e-3)  # the raster is not exact
    mid = sensor_midpoints(np.array([[0.0, 0.0, math.pi / 2]]), 4.0)
    np.testing.assert_allclose(mid, [[0.0, 4.0]], atol=1e-12)


def test_success_is_refused_off_the_line_and_for_lost_trials():
    e = np.r_[np.full(200, 0.05), np.full(400, 0.001)]
    # the window ending at step s holds 200 - (s - 99) steps of 0.05: the mean is <= 0.0125
    # once at most 23 do (0.05*23 + 0.001*77)/100 = 0.01227, i.e. from s = 276 on
    assert success_step(e, 0.05) == 276
    near = np.full(600, 0.5)
    assert success_step(e, 0.05, distance=near, max_distance=1.0) == 276
    far = near.copy()
    far[250:] = 5.0  # |E| small because the robot is beside the line: no success
    assert success_step(e, 0.05, distance=far, max_distance=1.0) is None
    assert success_step(e, 0.05, lost=True) is None
    with pytest.raises(ValueError, match="max_distance"):
        success_step(e, 0.05, distance=near)
    # a robot (reflex off) driving 5 cm beside a straight line reads |E| ~ 0 (its outer
    # look-ahead sensors still see the line, so it is not lost) but gets no success step
    cfg = SimConfig(noise_std=0.0, alpha=0.0)
    w = World(cfg, track=Track.straight(600.0))
    w.place(50.0, 5.0, 0.0)
    res = run_trial(w, None, 300)
    assert not res.lost_line
    assert np.abs(res.error).max() < 1e-3 and res.line_distance.min() > 4.9
    assert res.success_step(0.05) is None
    assert success_step(res.error, 0.05) is not None  # what |E| alone would have claimed


def test_delayed_pairing_lag1_is_the_closed_loop_learner():
    from rtcldl.sim import LearnerConfig, make_learner
    from rtcldl.sim.pairing import DelayedPairing

    cfg = SimConfig.preset("paper")
    a = run_trial(World(cfg, track="oval", seed=1), make_learner(8, 1e-2, 1), 400)
    lc = LearnerConfig()
    base = make_learner(8, 1e-2, 1, lc)
    b = run_trial(World(cfg, track="oval", seed=1), DelayedPairing(base.filterbank, base.network, 1), 400)
    np.testing.assert_allclose(b.error, a.error, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.action, a.action, rtol=0, atol=1e-12)
    c = run_trial(World(cfg, track="oval", seed=1), make_learner(8, 1e-2, 1, LearnerConfig(lag=3)), 400)
    assert not np.allclose(c.action, a.action)
    with pytest.raises(ValueError, match="lag"):
        DelayedPairing(base.filterbank, base.network, 0)

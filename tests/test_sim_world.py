"""World, body and sensors of the line-follower simulation."""
import math

import numpy as np
import pytest

from rtcldl.sim import _kernels
from rtcldl.sim.body import DynamicDrive, KinematicDrive
from rtcldl.sim.config import LookaheadRow, SimConfig
from rtcldl.sim.track import Track
from rtcldl.sim.world import World

CLEAN = SimConfig(noise_std=0.0)


@pytest.fixture(scope="module")
def straight():
    return World(CLEAN, track=Track.straight())


# ------------------------------------------------------------------ sensor geometry
def test_centred_on_straight_line_reads_zero(straight):
    e, p = straight.place(100.0, 0.0, 0.0)
    assert abs(e) < 1e-4 * CLEAN.error_gain * 10
    assert np.all(np.abs(p) < 5e-3 * CLEAN.lookahead_gain)
    # the sensors do see the line
    assert straight.readings[0] > 0.5 * CLEAN.error_gain
    assert straight.line_visible


@pytest.mark.parametrize("dy", [0.1, 0.3, 0.8, 1.5])
def test_shift_left_gives_negative_error_and_right_positive(straight, dy):
    e_left, p_left = straight.place(100.0, dy, 0.0)   # robot left of the line
    p_left = p_left.copy()
    e_right, p_right = straight.place(100.0, -dy, 0.0)
    assert e_left < 0 < e_right
    assert e_left == pytest.approx(-e_right, rel=0.05, abs=1e-4)
    # predictors share E's sign convention (positive: line on the robot's left)
    assert p_left.sum() < 0 < p_right.sum()


def test_heading_turned_left_reads_as_robot_left_of_line(straight):
    e, _ = straight.place(100.0, 0.0, 0.05)  # nose turned left: sensors left of the line
    assert e < 0


def test_error_slope_matches_finite_difference():
    k = CLEAN.error_slope()
    w = World(CLEAN, track=Track.straight())
    e, _ = w.place(100.0, 0.02, 0.0)
    assert k > 0
    assert e == pytest.approx(-k * 0.02, rel=0.05)


def test_sensor_layout_and_predictor_count():
    cfg = SimConfig()
    pos = cfg.sensor_positions()
    assert pos.shape == (2 + 16, 3)
    assert cfg.n_predictors == 8 and cfg.n_lookahead == 16
    assert [r.n for r in cfg.rows] == [8, 6, 2]
    # mirror pairs: same ahead, opposite lateral offsets
    assert np.allclose(pos[2::2, 0], pos[3::2, 0])
    assert np.allclose(pos[2::2, 1], -pos[3::2, 1])
    assert np.all(pos[2::2, 1] > 0)
    assert len(cfg.predictor_labels()) == 8


def _naive_reading(raster, wx, wy, sigma):
    """Footprint-weighted darkness straight from the drawn image (pixel centres)."""
    ppu = raster.px_per_cm
    img = raster.image.astype(np.float64)
    c = (wx - raster.x0) * ppu - 0.5
    r = (wy - raster.y0) * ppu - 0.5
    rad = int(math.ceil(4 * sigma * ppu)) + 1
    r0, c0 = int(round(r)), int(round(c))
    rows = np.arange(r0 - rad, r0 + rad + 1)
    cols = np.arange(c0 - rad, c0 + rad + 1)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    w = np.exp(-((rr - r) ** 2 + (cc - c) ** 2) / (2 * (sigma * ppu) ** 2))
    return 1.0 - float((w * img[rr, cc]).sum() / w.sum())


def test_kernel_matches_naive_footprint_integral():
    w = World(CLEAN, track="wavy")
    rng = np.random.default_rng(1)
    pts = w.track.points[rng.integers(0, len(w.track.points), 20)]
    for (x, y), th in zip(pts, rng.uniform(-np.pi, np.pi, 20)):
        x += rng.normal(0, 1.0)
        y += rng.normal(0, 1.0)
        e, p = w.place(x, y, th)
        c, s = math.cos(th), math.sin(th)
        local = CLEAN.sensor_positions()
        naive = np.array([g * _naive_reading(w.raster, x + a * c - l * s, y + a * s + l * c,
                                             CLEAN.sensor_sigma) for a, l, g in local])
        # bilinear look-ups in the pre-convolved raster vs. the direct integral:
        # within 0.6 % of each sensor's full scale
        np.testing.assert_array_less(np.abs(w.readings - naive), 6e-3 * local[:, 2])
        assert e == pytest.approx(naive[0] - naive[1], abs=1e-3)
        np.testing.assert_allclose(p, naive[2::2] - naive[3::2], atol=1.2e-2)


def test_bilinear_outside_is_bare_ground_and_nan_safe():
    img = np.zeros((4, 5))
    assert _kernels.bilinear(img, -1.0, 0.0) == 1.0
    assert _kernels.bilinear(img, 0.0, 10.0) == 1.0
    assert _kernels.bilinear(img, float("nan"), 1.0) == 1.0
    img = np.arange(20, dtype=float).reshape(4, 5)
    assert _kernels.bilinear(img, 1.5, 2.25) == pytest.approx(0.75 * 11.5 + 0.25 * 16.5)
    assert _kernels.bilinear(img, 4.0, 3.0) == pytest.approx(19.0)  # the far corner


# ------------------------------------------------------------------------ kinematics
def _circle(x0, y0, th0, vl, vr, b, t):
    v, w = (vl + vr) / 2, (vr - vl) / b
    if abs(w) < 1e-12:
        return x0 + v * t * math.cos(th0), y0 + v * t * math.sin(th0), th0
    r = v / w
    return (x0 + r * (math.sin(th0 + w * t) - math.sin(th0)),
            y0 - r * (math.cos(th0 + w * t) - math.cos(th0)), th0 + w * t)


@pytest.mark.parametrize("vl,vr", [(30.0, 50.0), (40.0, 40.0), (-10.0, 25.0), (20.0, -20.0)])
def test_kinematic_drive_follows_the_closed_form(vl, vr):
    cfg = SimConfig()
    d = KinematicDrive(cfg)
    d.place(3.0, -2.0, 0.4)
    for k in range(1, 301):
        x, y, th = d.drive(vl, vr)
        xe, ye, the = _circle(3.0, -2.0, 0.4, vl, vr, cfg.wheel_base, k * cfg.dt)
        assert math.hypot(x - xe, y - ye) < 1e-9
        assert th == pytest.approx(the, abs=1e-9)


def test_fast_and_public_pymunk_paths_agree_bit_for_bit():
    cfg = SimConfig()
    fast, slow = KinematicDrive(cfg, fast=True), KinematicDrive(cfg, fast=False)
    for d in (fast, slow):
        d.place(1.0, 2.0, 0.3)
    rng = np.random.default_rng(0)
    for vl, vr in rng.uniform(-20, 60, (200, 2)):
        assert fast.drive(vl, vr) == slow.drive(vl, vr)
    assert fast.pose() == slow.pose()


def test_dynamic_drive_stays_close_to_the_closed_form_at_low_speed():
    """Within 1 cm and 0.02 rad over 20 s of a 10 cm/s circle (the traction lag)."""
    cfg = SimConfig()
    d = DynamicDrive(cfg)
    d.place(0.0, 0.0, 0.0)
    vl, vr = 8.0, 12.0
    worst = 0.0
    for k in range(1, 401):
        x, y, th = d.drive(vl, vr)
        xe, ye, the = _circle(0.0, 0.0, 0.0, vl, vr, cfg.wheel_base, k * cfg.dt)
        worst = max(worst, math.hypot(x - xe, y - ye))
        assert abs(th - the) < 0.02
    assert worst < 1.0


def test_dynamic_drive_slides_in_a_turn_beyond_its_grip():
    """A spin-in-place request at speed, with little lateral grip, makes the body slip."""
    cfg = SimConfig(lateral_friction=50.0)
    d = DynamicDrive(cfg)
    d.place(0.0, 0.0, 0.0)
    for _ in range(40):
        d.drive(40.0, 40.0)
    for _ in range(20):
        x, y, th = d.drive(40.0, 80.0)
    # lateral velocity in the body frame is non-zero when it slides
    vx, vy = d.body.velocity
    lateral = -vx * math.sin(th) + vy * math.cos(th)
    assert abs(lateral) > 1.0


# ----------------------------------------------------------------------------- world
def test_world_step_moves_and_returns_buffers():
    w = World(CLEAN, track=Track.straight())
    w.place(50.0, 0.0, 0.0)
    e, p = w.step(40.0, 40.0)
    assert w.pose[0] == pytest.approx(50.0 + 40.0 * CLEAN.dt)
    assert p is w.predictors and e == w.error
    assert w.last_pose == w.pose


def test_wheel_speed_limit_clips():
    w = World(CLEAN.replace(wheel_speed_limit=30.0), track=Track.straight())
    w.place(50.0, 0.0, 0.0)
    w.step(100.0, 100.0)
    assert w.pose[0] == pytest.approx(50.0 + 30.0 * CLEAN.dt)


def test_lost_line_after_patience_steps():
    w = World(CLEAN, track=Track.straight())
    w.place(100.0, 30.0, 0.0)  # far from the line: the first reading without it
    assert not w.lost_line
    for k in range(CLEAN.lost_line_patience - 2):
        w.step(40.0, 40.0)
    assert w.steps_without_line == CLEAN.lost_line_patience - 1
    assert not w.lost_line
    w.step(40.0, 40.0)
    assert w.lost_line
    w.place(100.0, 0.0, 0.0)
    assert not w.lost_line


def test_noise_is_seeded_and_scaled_per_sensor():
    cfg = SimConfig(noise_std=0.05)
    a, b, c = (World(cfg, track=Track.straight(), seed=s) for s in (3, 3, 4))
    ra, rb, rc = [], [], []
    for w, out in ((a, ra), (b, rb), (c, rc)):
        w.place(100.0, 30.0, 0.0)  # bare ground: readings are pure noise
        for _ in range(300):
            w.step(0.0, 0.0)
            out.append(w.readings.copy())
    ra, rb, rc = map(np.array, (ra, rb, rc))
    assert np.array_equal(ra, rb)
    assert not np.array_equal(ra, rc)
    # std relative to each sensor's gain
    assert ra[:, 0].std() == pytest.approx(0.05 * cfg.error_gain, rel=0.15)
    assert ra[:, 5].std() == pytest.approx(0.05 * cfg.lookahead_gain, rel=0.15)
    a.reset()
    first = []
    for _ in range(3):
        a.step(0.0, 0.0)
        first.append(a.readings.copy())
    assert not np.array_equal(first[0], ra[0])  # reset returns to the start pose (on the line)


@pytest.mark.parametrize("kw,exc", [
    (dict(dt=0.0), ValueError), (dict(v0=float("nan")), ValueError), (dict(alpha=-1.0), ValueError),
    (dict(wheel_base="10"), TypeError), (dict(lost_line_patience=0), ValueError),
    (dict(line_threshold=1.5), ValueError), (dict(rows=()), TypeError)])
def test_config_rejects_bad_values(kw, exc):
    with pytest.raises(exc, match=next(iter(kw))):
        SimConfig(**kw)


def test_lookahead_row_rejects_odd_count():
    with pytest.raises(ValueError, match="n must be"):
        LookaheadRow(ahead=10.0, n=3, spacing=1.0)


def test_world_rejects_bad_arguments():
    with pytest.raises(ValueError, match="engine"):
        World(CLEAN, track=Track.straight(), engine="warp")
    with pytest.raises(TypeError, match="config"):
        World({"dt": 0.1}, track=Track.straight())
    w = World(CLEAN, track=Track.straight())
    with pytest.raises(ValueError, match="wheel speeds"):
        w.step(float("nan"), 1.0)
    with pytest.raises(ValueError, match="heading"):
        w.place(0.0, 0.0, float("inf"))


def test_config_to_dict_is_json_friendly():
    import json

    d = SimConfig().to_dict()
    json.dumps(d)
    assert d["v0"] == 40.0 and d["alpha"] == 200.0 and d["beta"] == 100.0
    assert d["rows"][0]["n"] == 8


def test_reflex_steering_turns_back_towards_the_line():
    w = World(CLEAN, track=Track.straight())
    e, _ = w.place(100.0, -0.8, 0.0)  # robot right of the line
    vl, vr = w.wheel_speeds(e)
    assert e > 0 and vr > vl  # turn left
    assert w.wheel_speeds(0.0, 0.01) == pytest.approx((CLEAN.v0 - CLEAN.beta * 0.01,
                                                       CLEAN.v0 + CLEAN.beta * 0.01))
    for _ in range(60):
        e, _ = w.step(*w.wheel_speeds(e))
    assert abs(w.pose[1]) < 0.3 and abs(w.pose[2]) < 0.05  # back on the line, aligned

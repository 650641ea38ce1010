"""Seeded track variants and random tracks, starts along a track, and the fast locate."""
import numpy as np
import pytest

from rtcldl.sim import Track
from rtcldl.sim.shapes import MIN_BEND_RADIUS


@pytest.mark.parametrize("make", [lambda s: Track.variant("wavy", s), lambda s: Track.variant("oval", s),
                                  lambda s: Track.random(s)])
def test_variants_are_seeded_smooth_and_distinct(make):
    a, b, c = make(3), make(3), make(4)
    np.testing.assert_array_equal(a.points, b.points)
    assert a.points.shape != c.points.shape or not np.allclose(a.points, c.points)
    for t in (a, c):
        assert 1.0 / np.abs(t.curvature()).max() >= MIN_BEND_RADIUS * 0.98  # resampling
        assert t.closed and t.name.endswith(("~3", "~4"))


def test_builtin_shapes_unchanged_and_bad_names():
    w = Track.builtin("wavy")
    r = np.hypot(*w.points.T)
    assert 0.85 * 100 < r.min() and r.max() < 1.15 * 100
    with pytest.raises(ValueError, match="name"):
        Track.variant("nope", 1)
    with pytest.raises(ValueError, match="seed"):
        Track.random(-1)


def test_start_pose_along_the_track_and_locate():
    t = Track.builtin("oval")
    assert t.start_pose(0.0) == t.start_pose()
    x, y, h = t.start_pose(0.25)
    d, idx = t.locate(np.array([[x, y]]))
    assert d[0] < 1e-9 and abs(idx[0] - len(t.points) // 4) <= 1
    q = t.points[::50] + np.random.default_rng(0).normal(0, 1.5, (len(t.points[::50]), 2))
    np.testing.assert_allclose(t.locate(q)[0], t.distance(q), atol=1e-9)
    with pytest.raises(ValueError, match="at"):
        t.start_pose(float("nan"))

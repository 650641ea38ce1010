"""Tracks: built-ins, CSV loading and rejection of unusable files."""
import math

import numpy as np
import pytest

from rtcldl.sim.config import SimConfig
from rtcldl.sim.track import BUILTIN_TRACKS, DEFAULT_TRACK, Track, TrackError


def test_at_least_three_builtin_closed_smooth_tracks():
    assert len(BUILTIN_TRACKS) >= 3 and DEFAULT_TRACK == "wavy"
    radii = {}
    for name in BUILTIN_TRACKS:
        tr = Track.builtin(name)
        assert tr.closed and tr.name == name
        assert tr.length > 300
        k = tr.curvature()
        radii[name] = 1 / np.abs(k).max()
        assert radii[name] > 20.0  # followable by the reflex
        # a closed loop turns once
        assert abs(abs(k @ np.full(len(k), tr.length / len(k))) - 2 * math.pi) < 0.05
    # a spread of curvatures across the set
    assert max(radii.values()) / min(radii.values()) > 1.2


def test_rasterised_line_is_dark_on_light_ground():
    cfg = SimConfig()
    r = Track.builtin("oval").rasterise(cfg)
    assert r.image.dtype == np.float32
    assert r.image.max() == pytest.approx(1.0)
    # a 2 cm line blurred with sigma 0.75 cm keeps ~82 % of its darkness at the centre
    assert 0.1 < r.image.min() < 0.25
    x0, x1, y0, y1 = r.extent
    assert r.image.shape == (round((y1 - y0) * cfg.px_per_cm), round((x1 - x0) * cfg.px_per_cm))
    # the line's area is about its width times its length
    dark = (1 - r.image).sum() / cfg.px_per_cm ** 2
    tr = Track.builtin("oval")
    assert dark == pytest.approx(cfg.line_width * tr.length, rel=0.1)


def _write(tmp_path, text, name="t.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_csv_track_loads_with_header_and_comments(tmp_path):
    phi = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    rows = "\n".join(f"{80 * math.cos(a):.4f},{50 * math.sin(a):.4f}" for a in phi)
    p = _write(tmp_path, "# an ellipse\nx,y\n" + rows + "\n\n", "ellipse.csv")
    tr = Track.from_csv(p)
    assert tr.closed and tr.name == "ellipse"
    assert tr.length == pytest.approx(2 * math.pi * math.sqrt((80 ** 2 + 50 ** 2) / 2), rel=0.03)
    assert Track.resolve(str(p)).length == pytest.approx(tr.length)


@pytest.mark.parametrize("text,match", [
    ("x,y\n0,0\n100,0\nfoo,3\n", "expected 'x,y'"),
    ("0,0,1\n", "expected 'x,y'"),
    ("0,0\n100,0\n", "at least 3"),
    ("0,0\n10,0\n10,10\n", "at least 100"),
    ("0,0\n100,0\n0,100\n100,100\n", "crosses itself"),  # a bow tie
    ("0,0\n1e7,0\n1e7,1e7\n", "at most"),  # metres typed as cm, say
    ("0,0\nnan,1\n5,5\n", "NaN"),
    ("x,y\n", "no 'x,y' rows"),
    ("", "no 'x,y' rows"),
])
def test_bad_csv_tracks_fail_cleanly(tmp_path, text, match):
    with pytest.raises(TrackError, match=match):
        Track.from_csv(_write(tmp_path, text))


def test_missing_file_and_binary_file(tmp_path):
    with pytest.raises(TrackError, match="neither a built-in"):
        Track.resolve(str(tmp_path / "nope.csv"))
    p = tmp_path / "b.csv"
    p.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(TrackError, match="cannot read"):
        Track.from_csv(p)


def test_figure_eight_is_rejected_but_a_square_is_fine():
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    with pytest.raises(TrackError, match="crosses"):
        Track(np.column_stack((100 * np.sin(t), 60 * np.sin(t) * np.cos(t))))
    sq = Track([(0, 0), (100, 0), (100, 100), (0, 100)])
    assert sq.length == pytest.approx(400)


def test_straight_track_and_bad_arguments():
    s = Track.straight(300.0)
    assert not s.closed and s.start_pose() == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="length"):
        Track.straight(1.0)
    with pytest.raises(ValueError, match="name"):
        Track.builtin("spiral")
    with pytest.raises(TypeError, match="track"):
        Track.resolve(3)
    with pytest.raises(TrackError, match="shape"):
        Track(np.zeros((5, 3)))


def test_distance_to_centreline():
    s = Track.straight(300.0)
    assert s.distance([[150.0, 2.5], [10.0, -1.0]]) == pytest.approx([2.5, 1.0], abs=0.01)


def test_oversized_raster_is_refused_before_allocating():
    phi = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    big = Track(np.column_stack((1500 * np.cos(phi), 1500 * np.sin(phi))))  # 94 m of line
    with pytest.raises(TrackError, match="raster would be"):
        big.rasterise(SimConfig())

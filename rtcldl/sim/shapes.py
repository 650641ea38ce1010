"""Centreline shapes: the built-in tracks, their seeded variants and seeded random tracks.

Every shape is a closed polar loop ``r(phi) = r0 * (1 + sum_k a_k cos(k phi + p_k))``
(the oval is an ellipse with an optional small harmonic), returned as an
``(n, 2)`` array of points in cm.  A *variant* of a built-in shape keeps its
harmonics and jitters them (amplitudes x U[0.85, 1.15], phases + U[-0.3, 0.3]
rad, size x U[0.92, 1.08], rotated by U[0, 2 pi)): the same kind of track, never
the same one.  A *random* track draws 2-3 harmonics of orders 2..7.  Both are
redrawn (same generator, so still deterministic) until the tightest bend has a
radius of at least :data:`MIN_BEND_RADIUS` cm, the tightest bend of the built-in
tracks, so that a variant is no harder for the reflex than the built-ins are.
"""
from __future__ import annotations

import numpy as np

__all__ = ["BUILTIN_SHAPES", "builtin_points", "variant_points", "random_points", "MIN_BEND_RADIUS"]

#: Radius (cm) of the tightest bend a generated track may have (``wavy``'s tightest is 28.6 cm).
MIN_BEND_RADIUS = 28.0
_N = 4000
_MAX_DRAWS = 200

#: name -> (kind, r0 or semi-axes, harmonics ``(k, a_k, p_k)``)
BUILTIN_SHAPES: dict[str, tuple[str, tuple[float, ...], tuple[tuple[int, float, float], ...]]] = {
    # a round loop whose rim undulates, like the paper's wavy loop: bend radii ~29 cm to straight-ish
    "wavy": ("polar", (100.0,), ((6, 0.08, 0.0), (2, 0.05, 0.5))),
    # gentle: an ellipse with two long, slightly curved sides
    "oval": ("ellipse", (130.0, 70.0), ()),
    # a lopsided loop with a mixture of harmonics: tight bends and long sweeps
    "twisty": ("polar", (95.0,), ((3, 0.12, 0.3), (5, 0.05, 1.1), (2, 0.10, -0.4))),
}


def _loop(kind: str, size: tuple[float, ...], terms, rotation: float = 0.0) -> np.ndarray:
    phi = np.linspace(0.0, 2.0 * np.pi, _N, endpoint=False)
    r = np.ones_like(phi)
    for k, a, p in terms:
        r += a * np.cos(k * phi + p)
    if kind == "polar":
        x, y = size[0] * r * np.cos(phi), size[0] * r * np.sin(phi)
    else:
        x, y = size[0] * r * np.cos(phi), size[1] * r * np.sin(phi)
    c, s = np.cos(rotation), np.sin(rotation)
    return np.column_stack((c * x - s * y, s * x + c * y))


def _tightest_radius(points: np.ndarray) -> float:
    p = points
    prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
    d1, d2 = (nxt - prev) / 2.0, nxt - 2.0 * p + prev
    k = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.hypot(d1[:, 0], d1[:, 1]) ** 3
    return float(1.0 / k.max())


def builtin_points(name: str) -> np.ndarray:
    """The points of a built-in shape (KeyError for an unknown name)."""
    kind, size, terms = BUILTIN_SHAPES[name]
    return _loop(kind, size, terms)


def _check_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    return int(seed)


def variant_points(name: str, seed: int) -> np.ndarray:
    """A seeded random smooth variant of built-in shape ``name`` (see the module docstring)."""
    kind, size, terms = BUILTIN_SHAPES[name]
    rng = np.random.default_rng([_check_seed(seed), 7919])
    if kind == "ellipse" and not terms:
        terms = ((3, 0.0, 0.0),)  # the oval's variants get a small third harmonic
    for _ in range(_MAX_DRAWS):
        scale = rng.uniform(0.92, 1.08)
        new = []
        for k, a, p in terms:
            amp = a * rng.uniform(0.85, 1.15) if a else rng.uniform(0.0, 0.03)
            new.append((k, amp, p + rng.uniform(-0.3, 0.3)))
        pts = _loop(kind, tuple(scale * s for s in size), tuple(new), rng.uniform(0, 2 * np.pi))
        if _tightest_radius(pts) >= MIN_BEND_RADIUS:
            return pts
    raise RuntimeError(f"no variant of {name!r} with bends of radius >= {MIN_BEND_RADIUS} cm "
                       f"in {_MAX_DRAWS} draws")  # pragma: no cover - the shapes allow it


def random_points(seed: int) -> np.ndarray:
    """A seeded random smooth closed track: radius 85-115 cm, 2-3 harmonics of order 2..7."""
    rng = np.random.default_rng([_check_seed(seed), 104729])
    for _ in range(_MAX_DRAWS):
        n = int(rng.integers(2, 4))
        ks = rng.choice(np.arange(2, 8), size=n, replace=False)
        terms = tuple((int(k), float(rng.uniform(0.02, 0.14)), float(rng.uniform(0, 2 * np.pi)))
                      for k in ks)
        pts = _loop("polar", (float(rng.uniform(85.0, 115.0)),), terms)
        if _tightest_radius(pts) >= MIN_BEND_RADIUS:
            return pts
    raise RuntimeError("no random track within the bend limit")  # pragma: no cover

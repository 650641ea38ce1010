"""Tracks: a dark centreline on light ground, and its raster.

A :class:`Track` is a polyline centreline in world units (cm, see
:mod:`rtcldl.sim.config`), closed (a loop) or open (the straight test track).
:meth:`Track.rasterise` draws it with OpenCV into a brightness image
(1 = bare ground, 0 = line) at ``SimConfig.px_per_cm`` and blurs it.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rtcldl.sim import shapes

if TYPE_CHECKING:  # pragma: no cover
    from rtcldl.sim.config import SimConfig

__all__ = ["Track", "TrackError", "Raster", "BUILTIN_TRACKS", "DEFAULT_TRACK"]


class TrackError(ValueError):
    """A track (usually a user's CSV file) cannot be used."""


#: Shortest usable loop (cm): the robot's sensor array spans about 20 cm.
MIN_PERIMETER = 100.0
#: Longest accepted line (cm); checked before resampling, which allocates a point per 0.5 cm.
MAX_LENGTH = 20000.0
_RESAMPLE_STEP = 0.5  # cm between centreline points after resampling
_SUPERSAMPLE = 4  # drawing resolution / raster resolution


#: Names of the built-in tracks; the first is the default.
BUILTIN_TRACKS: tuple[str, ...] = ("wavy", "oval", "twisty")
DEFAULT_TRACK = "wavy"


@dataclass(frozen=True)
class Raster:
    """A rasterised track.

    Attributes
    ----------
    image : ndarray, float32, (rows, cols)
        Brightness as drawn and blurred (1 = ground, 0 = line before the blur).
    sensed : ndarray, float64, (rows, cols)
        ``image`` convolved with the sensors' Gaussian footprint: one bilinear
        look-up in ``sensed`` equals a footprint-weighted average of ``image``.
    x0, y0 : float
        World coordinates (cm) of the corner of pixel (0, 0).
    px_per_cm : float
        Resolution.
    """

    image: np.ndarray
    sensed: np.ndarray
    x0: float
    y0: float
    px_per_cm: float

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` in cm, for ``matplotlib.imshow(origin='lower')``."""
        rows, cols = self.image.shape
        return (self.x0, self.x0 + cols / self.px_per_cm, self.y0, self.y0 + rows / self.px_per_cm)


def _resample(points: np.ndarray, closed: bool, step: float) -> np.ndarray:
    pts = np.vstack((points, points[:1])) if closed else points
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    total = s[-1]
    n = max(int(round(total / step)), 8)
    s_new = np.linspace(0.0, total, n, endpoint=not closed)
    return np.column_stack((np.interp(s_new, s, pts[:, 0]), np.interp(s_new, s, pts[:, 1])))


def _segments_cross(pts: np.ndarray, closed: bool) -> bool:
    """True if two non-adjacent segments of the polyline intersect."""
    a = pts
    b = np.roll(pts, -1, axis=0) if closed else pts[1:]
    a = a[: len(b)]
    n = len(a)
    d = b - a
    for i in range(n - 2):
        j0 = i + 2
        j1 = n - 1 if (closed and i == 0) else n  # the last segment touches the first
        if j0 >= j1:
            continue
        p, r = a[i], d[i]
        q, s = a[j0:j1], d[j0:j1]
        denom = r[0] * s[:, 1] - r[1] * s[:, 0]
        qp = q - p
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / denom
            u = (qp[:, 0] * r[1] - qp[:, 1] * r[0]) / denom
        hit = (denom != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
        if hit.any():
            return True
    return False


class Track:
    """A line to follow.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Centreline vertices ``x, y`` (cm).  A closed track is implicitly closed
        (do not repeat the first point).
    closed : bool
        Whether the line is a loop.
    name : str
        Label used in reports.

    Raises
    ------
    TrackError
        If the points are not finite, too few, the loop is shorter than
        ``MIN_PERIMETER`` or it crosses itself.
    """

    def __init__(self, points: "np.typing.ArrayLike", closed: bool = True, name: str = "track") -> None:
        try:
            pts = np.array(points, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TrackError(f"points must be numeric (n, 2) data: {exc}") from None
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise TrackError(f"points must have shape (n, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise TrackError("points contain NaN or infinite values")
        # drop consecutive duplicates (and a repeated closing point)
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.any(np.diff(pts, axis=0) != 0, axis=1)
        pts = pts[keep]
        if closed and len(pts) > 1 and np.all(pts[0] == pts[-1]):
            pts = pts[:-1]
        if len(pts) < (3 if closed else 2):
            raise TrackError(f"a {'closed' if closed else 'open'} track needs at least "
                             f"{3 if closed else 2} distinct points, got {len(pts)}")
        seg = np.hypot(*np.diff(np.vstack((pts, pts[:1])) if closed else pts, axis=0).T)
        length = float(seg.sum())
        if length < MIN_PERIMETER:
            raise TrackError(f"track is {length:.1f} cm long; at least {MIN_PERIMETER:g} cm is needed")
        if length > MAX_LENGTH:
            raise TrackError(f"track is {length:.4g} cm long; at most {MAX_LENGTH:g} cm is supported "
                             "(coordinates are in cm)")
        self.closed = bool(closed)
        self.name = str(name)
        self.points = _resample(pts, self.closed, _RESAMPLE_STEP)
        self.length = length
        check = _resample(pts, self.closed, max(length / 1500.0, 0.5))
        if _segments_cross(check, self.closed):
            raise TrackError("the centreline crosses itself")

    # ----------------------------------------------------------- constructors
    @classmethod
    def builtin(cls, name: str = DEFAULT_TRACK) -> "Track":
        """One of :data:`BUILTIN_TRACKS` (``"wavy"``, ``"oval"``, ``"twisty"``)."""
        if not isinstance(name, str):
            raise TypeError(f"name must be a str, got {type(name).__name__}")
        try:
            pts = shapes.builtin_points(name)
        except KeyError:
            raise ValueError(f"name must be one of {BUILTIN_TRACKS}, got {name!r}") from None
        return cls(pts, closed=True, name=name)

    @classmethod
    def variant(cls, name: str, seed: int) -> "Track":
        """A seeded random smooth variant of built-in track ``name`` (:mod:`rtcldl.sim.shapes`),
        named ``"<name>~<seed>"``."""
        if name not in BUILTIN_TRACKS:
            raise ValueError(f"name must be one of {BUILTIN_TRACKS}, got {name!r}")
        return cls(shapes.variant_points(name, seed), closed=True, name=f"{name}~{seed}")

    @classmethod
    def random(cls, seed: int) -> "Track":
        """A seeded random smooth closed track (:mod:`rtcldl.sim.shapes`), named ``"random~<seed>"``."""
        return cls(shapes.random_points(seed), closed=True, name=f"random~{seed}")

    @classmethod
    def straight(cls, length: float = 600.0, name: str = "straight") -> "Track":
        """An open straight line along +x from ``(0, 0)`` to ``(length, 0)``."""
        if not isinstance(length, (int, float)) or not math.isfinite(length) or length < MIN_PERIMETER:
            raise ValueError(f"length must be a finite number >= {MIN_PERIMETER:g}, got {length!r}")
        return cls([(0.0, 0.0), (float(length), 0.0)], closed=False, name=name)

    @classmethod
    def from_csv(cls, path: "str | os.PathLike[str]") -> "Track":
        """Load a closed centreline from a CSV file of ``x,y`` rows (cm).

        A first row that is not numeric (a header such as ``x,y``) is skipped;
        blank lines and lines starting with ``#`` are ignored.
        """
        path = os.fspath(path)
        try:
            with open(path, encoding="utf-8") as fh:
                lines = fh.read().splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise TrackError(f"cannot read track file {path!r}: {exc}") from None
        rows = []
        first = True
        for lineno, line in enumerate(lines, 1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            fields = [f.strip() for f in text.split(",")]
            try:
                values = [float(f) for f in fields]
            except ValueError:
                values = None
            if values is None and first:
                first = False
                continue  # a header such as "x,y"
            first = False
            if values is None or len(values) != 2:
                raise TrackError(f"{path}:{lineno}: expected 'x,y' (two numbers), got {text!r}")
            rows.append((values[0], values[1]))
        if not rows:
            raise TrackError(f"{path}: no 'x,y' rows found")
        try:
            return cls(rows, closed=True, name=os.path.splitext(os.path.basename(path))[0])
        except TrackError as exc:
            raise TrackError(f"{path}: {exc}") from None

    @classmethod
    def resolve(cls, spec: "str | os.PathLike[str] | Track") -> "Track":
        """A built-in name, a CSV path, or a Track (returned as is)."""
        if isinstance(spec, Track):
            return spec
        if isinstance(spec, str) and spec in BUILTIN_TRACKS:
            return cls.builtin(spec)
        if isinstance(spec, (str, os.PathLike)):
            if not os.path.exists(spec):
                raise TrackError(f"{os.fspath(spec)!r} is neither a built-in track "
                                 f"{BUILTIN_TRACKS} nor an existing CSV file")
            return cls.from_csv(spec)
        raise TypeError(f"track must be a name, a path or a Track, got {type(spec).__name__}")

    # ---------------------------------------------------------------- geometry
    def start_pose(self, at: float = 0.0) -> tuple[float, float, float]:
        """Pose ``(x, y, heading)`` on the line, facing along it.

        ``at`` is the fraction of the track's length from its first point
        (0: the first point; closed tracks wrap, open ones clip to the last segment).
        """
        if isinstance(at, bool) or not isinstance(at, (int, float, np.floating)) or not math.isfinite(at):
            raise ValueError(f"at must be a finite number, got {at!r}")
        n = len(self.points)
        i = int(math.floor((at % 1.0 if self.closed else min(max(at, 0.0), 1.0)) * n))
        i = min(i, n - 2) if not self.closed else i % n
        p0, p1 = self.points[i], self.points[(i + 1) % n]
        return float(p0[0]), float(p0[1]), math.atan2(p1[1] - p0[1], p1[0] - p0[0])

    def locate(self, xy: "np.typing.ArrayLike") -> tuple[np.ndarray, np.ndarray]:
        """Distance (cm) from each point ``xy`` (shape (n, 2)) to the centreline, and the
        index of the nearest resampled centreline point.

        Exact for points within a few cm of the line (the nearest vertex is found with a
        k-d tree, then the two segments beside it are projected on); far from the line it
        is exact whenever the nearest segment touches the nearest vertex.
        """
        from scipy.spatial import cKDTree

        q = np.asarray(xy, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != 2:
            raise ValueError(f"xy must have shape (n, 2), got {q.shape}")
        tree = getattr(self, "_tree", None)
        if tree is None:
            tree = self._tree = cKDTree(self.points)
        _, idx = tree.query(q)
        p = self.points
        n = len(p)
        best = np.full(len(q), np.inf)
        for j0 in (idx - 1, idx):  # the segments (j0, j0+1) that touch the nearest vertex
            if self.closed:
                a, b = p[j0 % n], p[(j0 + 1) % n]
                ok = np.ones(len(q), dtype=bool)
            else:
                ok = (j0 >= 0) & (j0 + 1 < n)
                a, b = p[np.clip(j0, 0, n - 1)], p[np.clip(j0 + 1, 0, n - 1)]
            d = b - a
            dd = np.maximum((d * d).sum(axis=1), 1e-300)
            t = np.clip(((q - a) * d).sum(axis=1) / dd, 0.0, 1.0)
            dist = np.hypot(*(q - a - t[:, None] * d).T)
            best = np.where(ok, np.minimum(best, dist), best)
        return best, idx

    def curvature(self) -> np.ndarray:
        """Signed curvature (1/cm) at each resampled point (closed tracks wrap)."""
        p = self.points
        if self.closed:
            prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
        else:
            prev = np.vstack((p[:1], p[:-1]))
            nxt = np.vstack((p[1:], p[-1:]))
        d1 = (nxt - prev) / 2.0
        d2 = nxt - 2.0 * p + prev
        num = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
        den = np.hypot(d1[:, 0], d1[:, 1]) ** 3
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(den > 0, num / den, 0.0)
        return k

    def distance(self, xy: "np.typing.ArrayLike") -> np.ndarray:
        """Distance (cm) from each point ``xy`` (shape (..., 2)) to the centreline polyline."""
        q = np.asarray(xy, dtype=np.float64)
        if q.shape[-1:] != (2,):
            raise ValueError(f"xy must have shape (..., 2), got {q.shape}")
        flat = q.reshape(-1, 2)
        a = self.points
        b = np.roll(a, -1, axis=0) if self.closed else a[1:]
        a = a[: len(b)]
        d = b - a
        dd = np.maximum((d * d).sum(axis=1), 1e-300)
        out = np.empty(len(flat))
        for i0 in range(0, len(flat), 128):  # chunks bound the memory
            blk = flat[i0:i0 + 128, None, :]
            t = np.clip(((blk - a) * d).sum(-1) / dd, 0.0, 1.0)
            near = a + t[..., None] * d
            out[i0:i0 + 128] = np.sqrt(((blk - near) ** 2).sum(-1).min(axis=1))
        return out.reshape(q.shape[:-1])

    def rasterise(self, config: "SimConfig") -> Raster:
        """Draw the line with OpenCV and blur it (see :class:`Raster`)."""
        import cv2

        ppu = float(config.px_per_cm)
        lo = self.points.min(axis=0) - config.margin
        # Put whole-cm world coordinates on the centres of drawing pixels: OpenCV's thick
        # lines are an odd number of pixels wide, so a line through a pixel centre is drawn
        # symmetric about it (a straight line at y = 0 then reads E = 0 exactly).
        step = 1.0 / (ppu * _SUPERSAMPLE)
        lo = (np.floor(lo) - 0.5 * step)
        hi = self.points.max(axis=0) + config.margin
        cols = int(math.ceil((hi[0] - lo[0]) * ppu))
        rows = int(math.ceil((hi[1] - lo[1]) * ppu))
        if rows * cols > 40_000_000:
            raise TrackError(f"track raster would be {rows}x{cols} px; scale the track down "
                             "or lower px_per_cm")
        # Draw at _SUPERSAMPLE x the resolution and average blocks down: an area-exact,
        # symmetric line edge (OpenCV's anti-aliasing alone is biased by a fraction of a pixel).
        ss = _SUPERSAMPLE
        img = np.full((rows * ss, cols * ss), 255, dtype=np.uint8)
        shift = 4  # sub-pixel vertices: coordinates in 1/16 px
        # pixel (r, c) covers [c, c+1) px; OpenCV puts integer coordinates at pixel centres
        pix = ((self.points - lo) * ppu * ss - 0.5) * (1 << shift)
        poly = np.round(pix).astype(np.int32).reshape(-1, 1, 2)
        thickness = max(1, int(round(config.line_width * ppu * ss)))
        cv2.polylines(img, [poly], isClosed=self.closed, color=0, thickness=thickness,
                      lineType=cv2.LINE_8, shift=shift)
        img = cv2.resize(img.astype(np.float32), (cols, rows), interpolation=cv2.INTER_AREA)
        image = img / np.float32(255.0)
        if config.blur_sigma > 0:
            image = cv2.GaussianBlur(image, (0, 0), sigmaX=config.blur_sigma * ppu,
                                     borderType=cv2.BORDER_REPLICATE)
        sensed = cv2.GaussianBlur(image.astype(np.float64), (0, 0), sigmaX=config.sensor_sigma * ppu,
                                  borderType=cv2.BORDER_REPLICATE)
        return Raster(image=image, sensed=np.ascontiguousarray(sensed), x0=float(lo[0]),
                      y0=float(lo[1]), px_per_cm=ppu)

    def __repr__(self) -> str:
        return (f"Track(name={self.name!r}, closed={self.closed}, length={self.length:.1f} cm, "
                f"n_points={len(self.points)})")

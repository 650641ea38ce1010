"""Describe your own reflex loop in a TOML file; ``rtcldl analyse --loop FILE`` analyses it.

Format (every key is checked; an error names the table and key)::

    [loop]
    dt = 0.05                 # sample time, s (> 0)
    T = 0                     # ticks by which the disturbance reaches the reflex late (optional)
    lag = 1                   # the learner's lag (optional, 0 or 1)

    [plant]                   # Q_R: loop input -> sensed state
    domain = "s"              # "z": num/den in descending powers of z; "s": continuous
    num = [2.0]               # coefficients, descending powers
    den = [1.0, 0.0, 0.0]
    method = "zoh"            # domain "s" only: "zoh", "tustin" or "matched"
    delay = 1                 # computational delay in ticks (z^-delay in series; optional)

    [reflex]                  # H_R
    gain = 0.5                # a P gain, or num/den (discrete, descending powers of z)

    [bank]                    # optional: the learner's filter bank (for the phase condition)
    n_filters = 5
    min_period = 3
    max_period = 10
    q = 0.51

    [sweep]                   # optional
    gains = [0.1, 0.2, 0.5, 1.0, 2.0]    # multipliers of H_R
    delays = [0, 1, 2, 3]                # extra ticks of computational delay

``load_loop(path)`` returns a :class:`LoopFile`; ``parse_loop(dict)`` does the
same from an already-parsed table.
"""
from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rtcldl.zspace.models import ReflexLoop

_METHODS = ("zoh", "tustin", "matched")
_TABLES = {"loop": {"dt", "T", "lag"}, "plant": {"domain", "num", "den", "method", "delay"},
           "reflex": {"gain", "num", "den"}, "bank": {"n_filters", "min_period", "max_period", "q"},
           "sweep": {"gains", "delays"}}


@dataclass
class LoopFile:
    """A loop read from a file.

    Attributes
    ----------
    loop : ReflexLoop
        ``Q_R`` (discretised, with the computational delay) and ``H_R``.
    dt : float
    lag : int
    plant_description : str
        How Q_R was obtained (domain, method, delay).
    bank : dict or None
        Filter-bank parameters for :class:`rtcldl.FilterBank`.
    gains, delays : list
        The sweep (multipliers of H_R; extra ticks of delay).
    """

    loop: ReflexLoop
    dt: float
    lag: int
    plant_description: str
    bank: dict | None
    gains: list[float] = field(default_factory=list)
    delays: list[int] = field(default_factory=list)
    path: str = ""


class LoopFileError(ValueError):
    """A loop file with a missing, unknown or invalid key (the message names it)."""


def _err(where: str, key: str, msg: str) -> LoopFileError:
    table, name = key.split(".", 1)
    return LoopFileError(f"{where}[{table}] {name}: {msg}")


def _num(tbl: dict, table: str, key: str, where: str, *, positive: bool = False, default: Any = None) -> float:
    if key not in tbl:
        if default is None:
            raise _err(where, f"{table}.{key}", "missing")
        return default
    v = tbl[key]
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
        raise _err(where, f"{table}.{key}", f"must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise _err(where, f"{table}.{key}", f"must be > 0, got {v!r}")
    return float(v)


def _int(tbl: dict, table: str, key: str, where: str, default: int, lo: int = 0) -> int:
    v = tbl.get(key, default)
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < lo:
        raise _err(where, f"{table}.{key}", f"must be an integer >= {lo}, got {v!r}")
    return int(v)


def _coeffs(tbl: dict, table: str, key: str, where: str) -> np.ndarray:
    if key not in tbl:
        raise _err(where, f"{table}.{key}", "missing")
    v = tbl[key]
    if not isinstance(v, list) or not v or not all(isinstance(x, numbers.Real) and not isinstance(x, bool)
                                                   for x in v):
        raise _err(where, f"{table}.{key}", f"must be a non-empty list of numbers, got {v!r}")
    arr = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise _err(where, f"{table}.{key}", "must be finite")
    if key == "den" and not np.any(arr):
        raise _err(where, f"{table}.{key}", "must not be all zeros")
    return arr


def load_loop(path: str | os.PathLike) -> LoopFile:
    """Read a loop file (TOML, see the module notes)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10: the same parser as a package
        import tomli as tomllib

    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise LoopFileError(f"{path}: not valid TOML: {exc}") from None
    return parse_loop(data, where=f"{os.fspath(path)}: ")


def parse_loop(data: dict, where: str = "") -> LoopFile:
    """Build a :class:`LoopFile` from a parsed TOML table."""
    import control

    if not isinstance(data, dict):
        raise LoopFileError(f"{where}expected a table")
    for name, value in data.items():
        if name not in _TABLES:
            raise LoopFileError(f"{where}unknown table [{name}] (expected {sorted(_TABLES)})")
        if not isinstance(value, dict):
            raise LoopFileError(f"{where}[{name}] must be a table")
        unknown = set(value) - _TABLES[name]
        if unknown:
            raise LoopFileError(f"{where}[{name}] unknown key(s) {sorted(unknown)} (expected {sorted(_TABLES[name])})")
    for name in ("loop", "plant", "reflex"):
        if name not in data:
            raise LoopFileError(f"{where}missing table [{name}]")
    lt, pt, rt = data["loop"], data["plant"], data["reflex"]
    dt = _num(lt, "loop", "dt", where, positive=True)
    T = _int(lt, "loop", "T", where, 0)
    lag = _int(lt, "loop", "lag", where, 1)
    if lag not in (0, 1):
        raise _err(where, "loop.lag", f"must be 0 or 1, got {lag}")
    domain = pt.get("domain", "z")
    if domain not in ("z", "s"):
        raise _err(where, "plant.domain", f"must be 'z' or 's', got {domain!r}")
    num, den = _coeffs(pt, "plant", "num", where), _coeffs(pt, "plant", "den", where)
    delay = _int(pt, "plant", "delay", where, 0)
    if domain == "s":
        method = pt.get("method", "zoh")
        if method not in _METHODS:
            raise _err(where, "plant.method", f"must be one of {_METHODS}, got {method!r}")
        if np.trim_zeros(num, "f").size > np.trim_zeros(den, "f").size:
            raise _err(where, "plant.num", "the continuous plant is improper (more zeros than poles)")
        q = control.sample_system(control.tf(num, den), dt, method=method)
        desc = f"continuous plant {_poly(num, 's')} / {_poly(den, 's')}, discretised by {method} at dt={dt:g} s"
    else:
        if "method" in pt:
            raise _err(where, "plant.method", "only for domain = 's' (a discrete plant is not discretised)")
        q = control.tf(num, den, dt=dt)
        desc = f"discrete plant {_poly(num, 'z')} / {_poly(den, 'z')}"
    if delay:
        q = q * control.tf([1.0], np.r_[1.0, np.zeros(delay)], dt=dt)
        desc += f", {delay} tick(s) of computational delay"
    q = control.minreal(control.tf(q), verbose=False)
    if "gain" in rt and ("num" in rt or "den" in rt):
        raise _err(where, "reflex.gain", "give gain or num/den, not both")
    if "gain" in rt:
        h: Any = _num(rt, "reflex", "gain", where)
    else:
        h = control.tf(_coeffs(rt, "reflex", "num", where), _coeffs(rt, "reflex", "den", where), dt=dt)
    try:
        loop = ReflexLoop(q, h, T=T, dt=dt)
    except ValueError as exc:
        raise LoopFileError(f"{where}[plant]/[reflex]: {exc}") from None
    bank = None
    if "bank" in data:
        bt = data["bank"]
        bank = dict(n_filters=_int(bt, "bank", "n_filters", where, 5, 1),
                    min_period=_num(bt, "bank", "min_period", where, positive=True, default=3.0),
                    max_period=_num(bt, "bank", "max_period", where, positive=True, default=10.0),
                    q=_num(bt, "bank", "q", where, positive=True, default=0.51))
    st = data.get("sweep", {})
    gains = st.get("gains", [0.25, 0.5, 1.0, 1.5, 2.0, 3.0])
    if not isinstance(gains, list) or not gains or not all(
            isinstance(g, numbers.Real) and not isinstance(g, bool) and math.isfinite(g) for g in gains):
        raise _err(where, "sweep.gains", f"must be a non-empty list of finite numbers, got {gains!r}")
    delays = st.get("delays", [0, 1, 2, 3])
    if not isinstance(delays, list) or not delays or not all(
            isinstance(d, numbers.Integral) and not isinstance(d, bool) and d >= 0 for d in delays):
        raise _err(where, "sweep.delays", f"must be a non-empty list of integers >= 0, got {delays!r}")
    return LoopFile(loop=loop, dt=dt, lag=lag, plant_description=desc, bank=bank,
                    gains=[float(g) for g in gains], delays=[int(d) for d in delays], path=where.rstrip(": "))


def _poly(c: np.ndarray, var: str) -> str:
    n = c.size - 1
    terms = []
    for i, v in enumerate(c):
        if v == 0:
            continue
        p = n - i
        terms.append(f"{v:g}" + ("" if p == 0 else f"{var}" if p == 1 else f"{var}^{p}"))
    return "(" + " + ".join(terms).replace("+ -", "- ") + ")" if terms else "0"

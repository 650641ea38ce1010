"""The crash-safe per-tick log, and its replay through a fresh learner.

File format (``*.rlog``)
------------------------
* line 1: a JSON header (``{"format": "rtcldl-robot-log", "version": 1, ...}``)
  ending in ``\\n``, holding the run's :class:`RobotConfig`, the number of
  predictors and sensors, and the name of the learner file saved beside the
  log at the start (``<log>.init.npz``);
* then fixed-size little-endian records, one per tick, each ending in a
  CRC-32 of the record's other bytes.

Records are appended through a buffer that is flushed to the OS at least
every ``log_flush_s`` (1 s) and at exit, so a ``kill -9`` loses at most the
last second.  A reader stops at the first incomplete or CRC-failing record
(a torn tail), never raising.
"""
from __future__ import annotations

import json
import os
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["TickLog", "read_log", "LogContents", "record_dtype", "FLAG_FRAME", "FLAG_LEARNER",
           "FLAG_LEARNING", "FLAG_LINKED", "FLAG_DIVERGED", "FLAG_SENT", "next_log_path"]

FORMAT = "rtcldl-robot-log"
VERSION = 1

# flags per tick
FLAG_LINKED = 1      # the link was up and sensors were fresh
FLAG_FRAME = 2       # a camera frame was available
FLAG_LEARNER = 4     # learner.step was called this tick
FLAG_LEARNING = 8    # ... with learning on
FLAG_DIVERGED = 16   # the learner raised DivergenceError this tick
FLAG_SENT = 32       # a MOTOR command was sent


def record_dtype(n_predictors: int, n_sensors: int) -> np.dtype:
    """One tick: times, signals, commands, timing, flags, sensors, predictors, CRC."""
    return np.dtype([
        ("tick", "<i8"), ("t", "<f8"), ("E", "<f8"), ("A_P", "<f8"), ("A_R", "<f8"),
        ("left_us", "<i4"), ("right_us", "<i4"), ("tick_ms", "<f8"), ("period_ms", "<f8"),
        ("flags", "<u4"), ("status", "<u4"), ("p_mean_abs", "<f8"), ("p_max_abs", "<f8"),
        ("counts", "<u2", (n_sensors,)), ("P", "<f8", (n_predictors,)), ("crc", "<u4"),
    ])


def next_log_path(directory: str | os.PathLike) -> str:
    """``DIR/run-NNNN.rlog`` with the next free number (the directory is created)."""
    d = os.fspath(directory)
    os.makedirs(d, exist_ok=True)
    n = 1
    while os.path.exists(os.path.join(d, f"run-{n:04d}.rlog")):
        n += 1
    return os.path.join(d, f"run-{n:04d}.rlog")


class TickLog:
    """Append-only tick log (see the module docstring).

    Parameters
    ----------
    path : str
        The ``.rlog`` file (must not exist).
    header : dict
        Extra header fields (the config, the learner file...).
    n_predictors, n_sensors : int
        Record layout.
    clock : callable
        Monotonic seconds, for the flush period.
    flush_s : float
        Longest time between flushes.
    """

    def __init__(self, path: str | os.PathLike, header: dict[str, Any], n_predictors: int,
                 n_sensors: int, clock: Any, flush_s: float = 1.0):
        self.path = os.fspath(path)
        self.dtype = record_dtype(n_predictors, n_sensors)
        self._rec = np.zeros(1, dtype=self.dtype)
        self._fh = open(self.path, "xb", buffering=256 * 1024)
        head = {"format": FORMAT, "version": VERSION, "n_predictors": n_predictors,
                "n_sensors": n_sensors, **header}
        self._fh.write(json.dumps(head, sort_keys=True).encode() + b"\n")
        self._fh.flush()
        self._clock = clock
        self._flush_s = float(flush_s)
        self._last_flush = clock()
        self.records = 0

    @property
    def record(self) -> np.ndarray:
        """The record to fill before :meth:`append` (a 1-element structured array)."""
        return self._rec

    def append(self) -> None:
        """Write the current record (with its CRC) and flush if a flush is due."""
        raw = self._rec.view(np.uint8)
        n = self.dtype.itemsize
        self._rec["crc"][0] = zlib.crc32(raw[:n - 4])
        self._fh.write(raw.tobytes())
        self.records += 1
        now = self._clock()
        if now - self._last_flush >= self._flush_s:
            self.flush(now)

    def flush(self, now: float | None = None) -> None:
        self._fh.flush()
        self._last_flush = self._clock() if now is None else now

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()


@dataclass
class LogContents:
    header: dict[str, Any]
    records: np.ndarray
    torn_bytes: int      # bytes after the last good record (a torn tail), 0 if none
    bad_crc: bool        # reading stopped at a record whose CRC failed


def read_log(path: str | os.PathLike) -> LogContents:
    """Read a log; a torn or corrupt tail is skipped (reported in the result), never fatal."""
    path = os.fspath(path)
    with open(path, "rb") as fh:
        data = fh.read()
    nl = data.find(b"\n")
    if nl < 0:
        raise ValueError(f"{path}: not an rtcldl robot log (no header line)")
    try:
        header = json.loads(data[:nl])
    except ValueError:
        raise ValueError(f"{path}: not an rtcldl robot log (bad header)") from None
    if header.get("format") != FORMAT:
        raise ValueError(f"{path}: not an rtcldl robot log")
    if header.get("version") != VERSION:
        raise ValueError(f"{path}: log version {header.get('version')} (this rtcldl reads {VERSION})")
    dt = record_dtype(int(header["n_predictors"]), int(header["n_sensors"]))
    body = data[nl + 1:]
    n = len(body) // dt.itemsize
    recs = np.frombuffer(body[:n * dt.itemsize], dtype=dt).copy()
    raw = np.frombuffer(body[:n * dt.itemsize], dtype=np.uint8).reshape(n, dt.itemsize)
    good = n
    for i in range(n):
        if zlib.crc32(raw[i, :-4].tobytes()) != int(recs["crc"][i]):
            good = i
            break
    torn = len(body) - good * dt.itemsize
    return LogContents(header, recs[:good], torn, good < n)



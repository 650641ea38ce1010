"""Replay a tick log through a fresh learner and check that it gives the same actions.

The log's header names the learner saved at the start of the run
(``<log>.init.npz``); every tick that stepped the learner is stepped again
with the logged predictors and error (float64, bit for bit), with learning on
or off as logged.  ``A_P`` and the two servo commands must come out
identical (compared as bit patterns).
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from rtcldl.robot import ticklog as TL
from rtcldl.robot.config import RobotConfig

__all__ = ["replay", "resolve_log"]


def resolve_log(path: str | os.PathLike) -> str:
    """A ``.rlog`` file, or a log directory (its newest ``run-NNNN.rlog``)."""
    p = os.fspath(path)
    if os.path.isdir(p):
        runs = sorted(f for f in os.listdir(p) if f.startswith("run-") and f.endswith(".rlog"))
        if not runs:
            raise FileNotFoundError(f"{p}: no run-NNNN.rlog in this directory")
        return os.path.join(p, runs[-1])
    if not os.path.isfile(p):
        raise FileNotFoundError(f"{p}: no such log")
    return p


def replay(path: str | os.PathLike, observer: Any = None) -> dict[str, Any]:
    """Run the log's ticks through a fresh learner; a report with ``identical``.

    ``observer(i, record, a_p, learner, same)``, if given, is called after each
    compared tick (the live view, :class:`rtcldl.robot.view.ReplayObserver`).
    """
    import rtcldl

    path = resolve_log(path)
    log = TL.read_log(path)
    hdr = log.header
    cfg = RobotConfig.from_dict(hdr["config"])
    learner = None
    if hdr.get("learner"):
        learner = rtcldl.ClosedLoopLearner.load(os.path.join(os.path.dirname(path), hdr["learner"]))
    recs = log.records
    mismatches = []
    diverged = 0
    for i in range(len(recs)):
        r = recs[i]
        flags = int(r["flags"])
        e = float(r["E"])
        a = 0.0
        if flags & TL.FLAG_LEARNER:
            if learner is None:
                mismatches.append(i)
                continue
            learner.learning = bool(flags & TL.FLAG_LEARNING)
            try:
                a = learner.step(np.array(r["P"], dtype=np.float64), e)
            except rtcldl.DivergenceError:
                a = 0.0
                diverged += 1
                learner.learning = False
                if not flags & TL.FLAG_DIVERGED:
                    mismatches.append(i)
                    continue
        same = np.float64(a).view(np.int64) == np.float64(r["A_P"]).view(np.int64)
        if flags & TL.FLAG_LINKED:
            v_l, v_r = cfg.steer(e, a)
            same = same and cfg.offset_us(v_l) == int(r["left_us"]) \
                and cfg.offset_us(v_r) == int(r["right_us"])
        if not same:
            mismatches.append(i)
        if observer is not None:
            observer(i, r, a, learner, bool(same))
    return {"log": path, "ticks": int(len(recs)), "identical": not mismatches,
            "mismatches": len(mismatches), "first_mismatch": mismatches[0] if mismatches else None,
            "learner_ticks": int(np.count_nonzero(recs["flags"] & TL.FLAG_LEARNER)),
            "diverged_ticks": diverged, "torn_bytes": log.torn_bytes, "bad_crc": log.bad_crc}

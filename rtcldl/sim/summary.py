"""The metrics of one trial against its reflex-only reference (``rtcldl sim --json``).

``rtcldl sim`` and ``rtcldl sweep`` both report a trial with :func:`trial_summary`, so a
sweep's ``trials.jsonl`` carries exactly the fields of ``rtcldl sim --json`` (less the
``files`` and ``wall_time_s`` of a single run).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence

from rtcldl.sim.trial import TrialResult

__all__ = ["Reference", "trial_summary"]


@dataclass(frozen=True)
class Reference:
    """What a trial's summary needs from the reflex-only run on the same world
    (track, seed, engine, config and steps)."""

    rms_error: float
    tail_rms_error: float
    mean_abs_error: float
    lost_line: bool

    @classmethod
    def of(cls, reflex: TrialResult) -> "Reference":
        """The reference figures of a reflex-only :class:`TrialResult`."""
        return cls(reflex.rms_error, reflex.tail_rms_error, reflex.mean_abs_error,
                   bool(reflex.lost_line))


def trial_summary(result: TrialResult, reflex: Reference, *, mode: str, steps: int,
                  learning_rate: float, seed: int, track: str, engine: str, preset: str,
                  pid: Optional[Sequence[float]] = None,
                  loop_response: Optional[str] = None) -> dict[str, Any]:
    """One JSON-friendly dict: the trial's settings, its error figures, the same figures of
    the reflex reference and their ratios, the success step and the failure flags.

    The success step (:meth:`TrialResult.success_step`) is None for a trial that lost the
    line, and also when the reflex reference itself lost it or never saw an error.
    """
    ref_mae = reflex.mean_abs_error
    succ = result.success_step(ref_mae) if ref_mae > 0 and not reflex.lost_line else None
    return {
        "mode": mode, "steps": steps, "steps_run": result.steps_run,
        "learning_rate": learning_rate if mode == "learn" else 0.0,
        "seed": seed, "track": track, "engine": engine, "preset": preset,
        "pid": list(pid) if mode == "pid" else None,
        "loop_response": loop_response if mode == "learn" else None,
        "rms_error": result.rms_error, "tail_rms_error": result.tail_rms_error,
        "mean_abs_error": result.mean_abs_error,
        "line_distance_rms_cm": result.line_distance_rms_cm,
        "line_distance_max_cm": result.line_distance_max_cm,
        "success_distance_cm": result.success_distance,
        "reflex_rms_error": reflex.rms_error, "reflex_tail_rms_error": reflex.tail_rms_error,
        "reflex_mean_abs_error": ref_mae,
        "rms_ratio": result.rms_error / reflex.rms_error if reflex.rms_error > 0 else None,
        "tail_rms_ratio": (result.tail_rms_error / reflex.tail_rms_error
                           if reflex.tail_rms_error > 0 else None),
        "success_step": succ, "lost_line": bool(result.lost_line),
        "reflex_lost_line": bool(reflex.lost_line), "diverged": bool(result.diverged),
        "final_weight_distance": (result.weight_distance[-1].tolist()
                                  if len(result.wd_steps) else None),
    }

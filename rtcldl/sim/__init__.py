"""Simulated line follower for closed-loop deep learning (the paper's simulation study).

A differential-drive robot in a pymunk ``Space`` follows a dark line on a
rasterised track with a reflex ``V_R = V0 + alpha E``, ``V_L = V0 - alpha E``
(``E = G_L - G_R`` from two ground sensors); a :class:`rtcldl.ClosedLoopLearner`
fed by 16 look-ahead sensors learns, from ``E`` alone, a predictive action
``A_P`` that steers ahead of the bends (``+/- beta A_P``).

Modules: :mod:`~rtcldl.sim.config` (every parameter, units and sign
conventions), :mod:`~rtcldl.sim.track`, :mod:`~rtcldl.sim.body` (pymunk
drives), :mod:`~rtcldl.sim._kernels` (numba sensors), :mod:`~rtcldl.sim.world`,
:mod:`~rtcldl.sim.trial`, :mod:`~rtcldl.sim.metrics`,
:mod:`~rtcldl.sim.reproduce` (the study), :mod:`~rtcldl.sim.report`
(verdicts, results.md) and :mod:`~rtcldl.sim.figures` (matplotlib, lazily).

Example
-------
>>> from rtcldl.sim import trial
>>> ref = trial("wavy", "reflex", steps=2000)
>>> lrn = trial("wavy", "learn", learning_rate=1e-2, steps=2000)
>>> lrn.rms_error < 0.5 * ref.rms_error
True
"""
from rtcldl.sim.config import PRESETS, LearnerConfig, LookaheadRow, SimConfig
from rtcldl.sim.controllers import PID
from rtcldl.sim.metrics import mean_abs, moving_average, rms, success_step, tail_rms
from rtcldl.sim.track import BUILTIN_TRACKS, DEFAULT_TRACK, Raster, Track, TrackError
from rtcldl.sim.trial import TrialResult, make_learner, run_trial, trial
from rtcldl.sim.world import World

__all__ = [
    "SimConfig", "PRESETS", "PID", "LearnerConfig", "LookaheadRow", "Track", "TrackError", "Raster",
    "BUILTIN_TRACKS", "DEFAULT_TRACK", "World", "TrialResult", "make_learner", "run_trial",
    "trial", "rms", "tail_rms", "mean_abs", "moving_average", "success_step",
]

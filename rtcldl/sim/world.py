"""The line-follower world: a track raster, a pymunk body and the ground sensors.

:class:`World` is also the open-loop plant for small-signal checks
(``rtcldl.zspace``): place the robot with :meth:`World.place` and drive it
with :meth:`World.step`, which returns the sensors after the move.
"""
from __future__ import annotations

import math
import os
from typing import Union

import numpy as np

from rtcldl._checks import as_float, as_int, isfinite
from rtcldl.sim import _kernels
from rtcldl.sim.body import ENGINES, make_drive
from rtcldl.sim.config import SimConfig
from rtcldl.sim.track import Raster, Track

__all__ = ["World"]

TrackLike = Union[str, "os.PathLike[str]", Track]
_NOISE_BLOCK = 2048  # noise rows drawn at once (one draw per block keeps the tick cheap)


def _finite(name: str, value: object) -> float:
    return as_float(value, name)


class World:
    """A simulated line follower.

    Parameters
    ----------
    config : SimConfig, optional
        Physical parameters (default ``SimConfig()``).
    track : str, path or Track
        A built-in track name, a CSV file, or a :class:`Track` (default ``"wavy"``).
    engine : {"kinematic", "dynamic"}
        Body model (see :mod:`rtcldl.sim.body`).
    seed : int
        Seed of the world's ``numpy.random.Generator`` (sensor noise).
    raster : Raster, optional
        A raster of this track made with this config (re-use saves ~0.1 s per world).

    Notes
    -----
    After construction the robot stands at the track's start pose and the
    sensors have been read.  :meth:`step` returns ``(E, P)`` where ``P`` is
    the world's own predictor buffer, overwritten by the next call: copy it to
    keep it.
    """

    def __init__(self, config: SimConfig | None = None, track: TrackLike = "wavy",
                 engine: str = "kinematic", seed: int = 0, raster: Raster | None = None) -> None:
        if config is None:
            config = SimConfig()
        if not isinstance(config, SimConfig):
            raise TypeError(f"config must be a SimConfig, got {type(config).__name__}")
        if engine not in ENGINES:
            # the compiled engine runs whole episodes, not one step at a time
            hint = ("; 'njit' is a whole-episode engine: trial(engine='njit') or "
                    "rtcldl.sim.episode.run_episode(world, ...)") if engine == "njit" else ""
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}{hint}")
        seed = as_int(seed, "seed", 0)
        self.config = config
        self.track = Track.resolve(track)
        self.engine = engine
        self.seed = int(seed)
        self.raster = self.track.rasterise(config) if raster is None else raster
        self._img = self.raster.sensed
        self._local = config.sensor_positions()
        n = self._local.shape[0]
        self._par = np.array([self.raster.x0, self.raster.y0, self.raster.px_per_cm])
        # one output buffer for the kernel; readings and predictors are views into it
        self._out = np.zeros(_kernels.OUT_READINGS + n + config.n_predictors)
        self.readings = self._out[_kernels.OUT_READINGS:_kernels.OUT_READINGS + n]
        self.predictors = self._out[_kernels.OUT_READINGS + n:]
        self._rng = np.random.default_rng(self.seed)
        self._noise = np.zeros((_NOISE_BLOCK if config.noise_std > 0 else 1, n))
        self._noise_row = _NOISE_BLOCK
        self._see = config.line_threshold
        self._lim = None if math.isinf(config.wheel_speed_limit) else config.wheel_speed_limit
        self._drive = make_drive(config, engine)
        # actuator: a FIFO of commanded speeds (the delay) and each wheel's lagged speed
        self._delay = config.actuation_delay
        self._lag_gain = (1.0 - math.exp(-config.dt / config.motor_time_constant)
                          if config.motor_time_constant > 0 else 1.0)
        self._fifo = [(0.0, 0.0)] * self._delay
        self._wheels = (0.0, 0.0)
        self.error = 0.0
        self.last_pose = (0.0, 0.0, 0.0)
        self.steps_without_line = 0
        self.place(*self.track.start_pose())

    # ------------------------------------------------------------------ state
    @property
    def pose(self) -> tuple[float, float, float]:
        """``(x, y, heading)`` in cm, cm, rad."""
        return self._drive.pose()

    @property
    def body(self):
        """The pymunk ``Body`` (read it; move it only through :meth:`place`/:meth:`step`)."""
        return self._drive.body

    @property
    def space(self):
        """The pymunk ``Space`` holding the body."""
        return self._drive.space

    @property
    def line_visible(self) -> bool:
        """Whether any sensor saw the line at the last reading."""
        return self.steps_without_line == 0

    @property
    def lost_line(self) -> bool:
        """True once no sensor has seen the line for ``lost_line_patience`` steps."""
        return self.steps_without_line >= self.config.lost_line_patience

    @property
    def wheel_state(self) -> tuple[float, float]:
        """``(V_L, V_R)`` (cm/s) the wheels turned at during the last :meth:`step`
        (after the clip, the actuation delay and the motor lag; 0 after :meth:`place`)."""
        return self._wheels

    # ---------------------------------------------------------------- actions
    def place(self, x: float, y: float, heading: float) -> tuple[float, np.ndarray]:
        """Put the robot at rest at a pose and read the sensors; returns ``(E, P)``."""
        x, y, heading = _finite("x", x), _finite("y", y), _finite("heading", heading)
        self._drive.place(x, y, heading)
        self._fifo = [(0.0, 0.0)] * self._delay  # at rest: no command in flight
        self._wheels = (0.0, 0.0)
        self.steps_without_line = 0
        return self.sense()

    def reset(self) -> tuple[float, np.ndarray]:
        """Back to the start pose, line counter cleared, noise generator re-seeded."""
        self._rng = np.random.default_rng(self.seed)
        self._noise_row = _NOISE_BLOCK
        return self.place(*self.track.start_pose())

    def sense(self) -> tuple[float, np.ndarray]:
        """Read the sensors at the current pose (draws noise if enabled)."""
        x, y, theta = self._drive.pose()
        return self._sense(x, y, theta)

    def _sense(self, x: float, y: float, theta: float) -> tuple[float, np.ndarray]:
        row = 0
        if self.config.noise_std > 0:
            if self._noise_row >= _NOISE_BLOCK:
                # relative to each sensor's gain: a fraction of its full scale
                self._noise = self._rng.normal(0.0, self.config.noise_std, self._noise.shape)
                self._noise *= self._local[:, 2]
                self._noise_row = 0
            row = self._noise_row
            self._noise_row += 1
        self.last_pose = (x, y, theta)
        out = self._out
        e = _kernels.sense(self._img, self._local, self._par, x, y, theta, self._noise, row, out)
        if out[1] > self._see:
            self.steps_without_line = 0
        else:
            self.steps_without_line += 1
        self.error = e
        return e, self.predictors

    def step(self, v_left: float, v_right: float) -> tuple[float, np.ndarray]:
        """Drive with wheel speeds (cm/s) for one ``dt``, then read the sensors.

        Speeds beyond ``config.wheel_speed_limit`` are clipped.  Returns
        ``(E, P)`` (``P`` is the world's buffer, see the class notes).

        With ``config.actuation_delay = d`` the speeds of this call drive the
        wheels from the ``d``-th call after it on; with
        ``config.motor_time_constant = tau > 0`` each wheel's speed follows
        that (delayed) command through a first-order lag (see
        :mod:`rtcldl.sim.config`, "Actuator").  The latency lives here so that
        every controller that drives the world sees the same plant.
        """
        lim = self._lim
        v_left = float(v_left)
        v_right = float(v_right)
        if not (isfinite(v_left) and isfinite(v_right)):
            raise ValueError(f"wheel speeds must be finite, got v_left={v_left!r}, v_right={v_right!r}")
        if lim is not None:
            v_left = min(max(v_left, -lim), lim)
            v_right = min(max(v_right, -lim), lim)
        if self._delay:
            fifo = self._fifo
            fifo.append((v_left, v_right))
            v_left, v_right = fifo.pop(0)
        if self._lag_gain != 1.0:
            a = self._lag_gain
            wl, wr = self._wheels
            v_left = wl + a * (v_left - wl)
            v_right = wr + a * (v_right - wr)
        self._wheels = (v_left, v_right)
        x, y, theta = self._drive.drive(v_left, v_right)
        return self._sense(x, y, theta)

    def wheel_speeds(self, error: float, action: float = 0.0) -> tuple[float, float]:
        """``(V_L, V_R)`` for error ``E`` and predictive action ``A_P`` (steering law)."""
        c = self.config
        u = c.alpha * error + c.beta * action
        return c.v0 - u, c.v0 + u

"""The fixed-rate control loop that runs on the Pi (or against the simulated robot).

Per tick (period ``1/rate_hz`` on a monotonic clock):

1. service the link (read the newest ``SENSORS``; detect loss; re-connect);
2. while the link is down: send nothing (the firmware has stopped the
   motors), log the tick, go on;
3. ``E`` from the newest light-sensor counts;
4. the newest camera frame -> predictors -> ``A_P = learner.step(P, E)``; with
   no frame, ``A_P = 0`` (reflex only, the learner is not stepped) and after
   ``camera_stop_ticks`` ticks without one the loop stops safely;
   a :class:`rtcldl.DivergenceError` keeps the last good weights, turns
   learning off and drives on the reflex from then on;
5. ``V_L, V_R = v0 -/+ (alpha E + beta A_P)`` -> servo offsets -> ``MOTOR``;
6. log the tick; checkpoint the weights every ``checkpoint_every_s``.

In lockstep (``lockstep=True``, ``--rate 0``) the loop does not sleep: after
``MOTOR`` it waits for the ``SENSORS`` that acknowledges it (the simulated
Arduino advances the world in between), bounded by the link supervision.
``clock`` and ``sleep`` are injectable; nothing in a tick blocks on I/O
except that lockstep wait.  ``tick_ms`` is the host's compute time from the
start of a tick to the command being written, without the time the camera
source took to produce the frame (``camera_ms``: the synthetic renderer in
lockstep; on hardware the camera thread has the frame ready).
"""
from __future__ import annotations

import math
import time
from array import array
from typing import Any, Callable

import numpy as np

from rtcldl.errors import DivergenceError
from rtcldl.robot import ticklog as TL
from rtcldl.robot.config import RobotConfig

__all__ = ["RobotLoop", "LoopStats"]


class LoopStats:
    """Timing and fault counters of a run."""

    def __init__(self) -> None:
        self.ticks = 0
        self.tick_s = array("d")
        self.camera_s = array("d")
        self.period_s = array("d")
        self.overruns = 0
        self.frames_dropped = 0
        self.camera_dropouts = 0
        self.link_down_ticks = 0
        self.diverged_at: int | None = None
        self.checkpoints = 0
        self.errors = array("d")

    def summary(self, period: float | None) -> dict[str, Any]:
        t = np.asarray(self.tick_s) * 1e3
        p = np.asarray(self.period_s) * 1e3
        jit = np.abs(p - period * 1e3) if period else p - np.median(p) if p.size else p

        def q(x: np.ndarray, f: float) -> float | None:
            return float(np.percentile(x, f)) if x.size else None

        return {"ticks": self.ticks, "overruns": self.overruns, "tick_ms_p50": q(t, 50),
                "tick_ms_p99": q(t, 99), "camera_ms_p50": q(np.asarray(self.camera_s) * 1e3, 50),
                "tick_ms_max": float(t.max()) if t.size else None,
                "period_ms_p50": q(p, 50),
                "period_jitter_ms_p99": q(np.abs(jit), 99) if p.size else None,
                "frames_dropped": self.frames_dropped, "camera_dropouts": self.camera_dropouts,
                "link_down_ticks": self.link_down_ticks, "diverged_at": self.diverged_at,
                "checkpoints": self.checkpoints}


class RobotLoop:
    """The control loop (see the module docstring).

    Parameters
    ----------
    config : RobotConfig
    link : SerialLink
        Linked before :meth:`run` (the loop re-connects it when it drops).
    camera : DirectCamera or CameraThread
        ``get(now) -> frame | None``.
    predictors : FramePredictors
    error : LightSensorError
    learner : ClosedLoopLearner or None
        None (or ``reflex_only``) drives on the reflex alone.
    lockstep : bool
    log : TickLog or None
    checkpoint : str or None
        Path for ``learner.save`` (atomic), every ``checkpoint_every_s`` and at exit.
    clock, sleep : callables
        Monotonic seconds and a sleep (injectable for tests).
    giveup_s : float
        Stop (``stopped_reason = "link_lost"``) after the link has been down this long.
    """

    def __init__(self, config: RobotConfig, link: Any, camera: Any, predictors: Any, error: Any,
                 learner: Any = None, *, reflex_only: bool = False, lockstep: bool = False,
                 log: TL.TickLog | None = None, checkpoint: str | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, giveup_s: float = 30.0):
        self.config = config
        self.link, self.camera = link, camera
        self.predictors, self.error = predictors, error
        self.learner = None if reflex_only else learner
        self.lockstep = bool(lockstep)
        self.log = log
        self.checkpoint = checkpoint
        self.clock, self.sleep = clock, sleep
        self.stats = LoopStats()
        self.stop_requested: str | None = None
        self.stopped_reason: str | None = None
        self.diverged = False
        self._missing = 0
        self._down_since: float | None = None
        self.giveup_s = float(giveup_s)
        self._zeros = np.zeros(predictors.n_predictors)
        # observer(loop, now, frame, p, e, a_p, a_r, flags) once per tick (the live view,
        # rtcldl.robot.view); it must not block, and its time counts in tick_ms
        self.observer: Callable[..., None] | None = None

    def request_stop(self, reason: str = "signal") -> None:
        """Ask the loop to stop at the end of the current tick (signal handlers call this)."""
        self.stop_requested = reason

    # ------------------------------------------------------------------ one tick
    def _tick(self, now: float) -> None:
        cfg, link, st = self.config, self.link, self.stats
        rec = self.log.record if self.log is not None else None
        link.service(now)
        if self.lockstep and not (link.linked and link.sensors is not None):
            # the world is frozen while the link is down: wait for it instead of ticking
            end = self.clock() + self.giveup_s
            while not (link.linked and link.sensors is not None) and self.clock() < end:
                link.wait(0.01)
                link.service()
            now = self.clock()
        flags = 0
        cam_s = 0.0
        e = a_p = a_r = 0.0
        left = right = 0
        p = self._zeros
        frame = None
        sensors = link.sensors if link.linked else None
        if sensors is None or len(sensors.values) != self.error.n:
            st.link_down_ticks += 1
            if self._down_since is None:
                self._down_since = now
            elif now - self._down_since > self.giveup_s:
                self.stop_requested = "link_lost"
        else:
            self._down_since = None
            flags |= TL.FLAG_LINKED
            e = self.error.update(sensors.values)
            c0 = self.clock()
            frame = self.camera.get(now)
            cam_s = self.clock() - c0
            if frame is None:
                st.frames_dropped += 1
                if self._missing == 0:
                    st.camera_dropouts += 1
                self._missing += 1
                if self._missing >= cfg.camera_stop_ticks:
                    self.stop_requested = "camera_lost"
            else:
                self._missing = 0
                flags |= TL.FLAG_FRAME
                p = self.predictors(frame)
                if self.learner is not None and not self.diverged:
                    flags |= TL.FLAG_LEARNER | (TL.FLAG_LEARNING if self.learner.learning else 0)
                    try:
                        a_p = self.learner.step(p, e)
                    except DivergenceError:
                        # the update was refused: weights are the last good ones
                        flags |= TL.FLAG_DIVERGED
                        self.diverged = True
                        self.learner.learning = False
                        st.diverged_at = st.ticks
                        a_p = 0.0
            a_r = cfg.alpha * e
            v_l, v_r = cfg.steer(e, a_p)
            left, right = cfg.offset_us(v_l), cfg.offset_us(v_r)
            seq = link.send_motor(left, right) if self.stop_requested != "camera_lost" else None
            if seq is not None:
                flags |= TL.FLAG_SENT
        if self.observer is not None:
            self.observer(self, now, frame, p, e, a_p, a_r, flags)
        done = self.clock()
        st.camera_s.append(cam_s)
        done -= cam_s  # the host's compute: without the time the source took to make the frame
        st.tick_s.append(done - now)
        if flags & TL.FLAG_LINKED:  # E was measured (a tick with the link down has none)
            st.errors.append(e)
        if done - now > cfg.dt and not self.lockstep:
            st.overruns += 1
        if rec is not None:
            rec["tick"] = st.ticks
            rec["t"] = now
            rec["E"], rec["A_P"], rec["A_R"] = e, a_p, a_r
            rec["left_us"], rec["right_us"] = left, right
            rec["tick_ms"] = (done - now) * 1e3
            rec["period_ms"] = (st.period_s[-1] * 1e3) if st.period_s else 0.0
            rec["flags"] = flags
            rec["status"] = sensors.status if sensors is not None else 0
            rec["p_mean_abs"] = float(np.mean(np.abs(p)))
            rec["p_max_abs"] = float(np.max(np.abs(p)))
            if sensors is not None and len(sensors.values) == rec["counts"].shape[1]:
                rec["counts"][0] = sensors.values
            else:
                rec["counts"] = 0
            rec["P"][0] = p
            self.log.append()
        st.ticks += 1
        if self.lockstep and flags & TL.FLAG_SENT:
            link.wait_ack(seq)

    # ------------------------------------------------------------------ the run
    def run(self, steps: int | None = None) -> dict[str, Any]:
        """Run until ``steps`` ticks (None: until stopped); return the summary."""
        cfg, st = self.config, self.stats
        period = cfg.dt
        last_ckpt = self.clock()
        next_t = self.clock()
        last_start = None
        try:
            while True:
                if steps is not None and st.ticks >= steps:
                    self.stopped_reason = "steps"
                    break
                if self.stop_requested:
                    self.stopped_reason = self.stop_requested
                    break
                now = self.clock()
                if not self.lockstep:
                    if now < next_t:
                        self.sleep(next_t - now)
                        now = self.clock()
                if last_start is not None:
                    st.period_s.append(now - last_start)
                last_start = now
                self._tick(now)
                if not self.lockstep:
                    next_t += period
                    late = self.clock() - next_t
                    if late > 0:  # a missed slot: skip it rather than burst to catch up
                        skipped = math.ceil(late / period)
                        next_t += skipped * period
                if self.checkpoint and self.learner is not None and \
                        self.clock() - last_ckpt >= cfg.checkpoint_every_s:
                    self.learner.save(self.checkpoint)
                    st.checkpoints += 1
                    last_ckpt = self.clock()
        finally:
            self._shutdown()
        return self.summary()

    def _shutdown(self) -> None:
        if self.stopped_reason is None:
            self.stopped_reason = "error"
        try:
            self.link.close()  # sends STOP first
        finally:
            if self.log is not None:
                self.log.close()
            if self.checkpoint and self.learner is not None:
                self.learner.save(self.checkpoint)
                self.stats.checkpoints += 1

    def summary(self) -> dict[str, Any]:
        out = self.stats.summary(None if self.lockstep else self.config.dt)
        errs = np.asarray(self.stats.errors)
        out["rms_error"] = float(np.sqrt(np.mean(errs ** 2))) if errs.size else None
        out["mean_abs_error"] = float(np.mean(np.abs(errs))) if errs.size else None
        link = self.link
        out.update({"link_errors": link.link_errors, "link_error_kinds": dict(link.errors),
                    "reconnects": link.reconnects, "link_losses": dict(link.losses),
                    "link_last_loss": getattr(link, "last_loss", ""),
                    "device_errors": {str(k): v for k, v in link.device_errors.items()},
                    "device_rx_errors": link.sensors.rx_errors if link.sensors else 0,
                    "stopped_reason": self.stopped_reason, "diverged": self.diverged})
        cam_err = getattr(self.camera, "error", None)
        if cam_err is not None:
            out["camera_error"] = f"{cam_err.__class__.__name__}: {cam_err}"
        return out


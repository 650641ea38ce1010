"""Assemble and run a session: the real robot, or the same loop against the simulated one.

:func:`run_sim` builds the simulated world (``dt = 1/rate``), the simulated
Arduino (or the emulated firmware) behind a pty, a synthetic camera, the
link and the loop, runs it, and (by default) runs a reflex-only reference of
the same length, track and seed.  :func:`run_hardware` does the same with a
real port and camera.  Both return the JSON-ready summary.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Any

import numpy as np

from rtcldl.robot.config import RobotConfig

__all__ = ["run_sim", "run_hardware", "make_device", "calibrate_spin", "SessionError"]


class SessionError(RuntimeError):
    """A session cannot start (bad option, missing part); the message says why."""


def make_device(plant: Any, lockstep: bool, faults: Any = None, firmware: str | None = None,
                protocol: int | None = None) -> Any:
    """The simulated Arduino, or with ``firmware`` the real ELF in the emulator."""
    if firmware is not None:
        try:
            from rtcldl.robot.emulator import EmulatedArduino
        except ModuleNotFoundError as exc:
            if exc.name in ("rtcldl.robot.emulator",):
                raise SessionError("--firmware needs rtcldl.robot.emulator (the simavr harness), "
                                   "which this build does not include") from None
            raise
        if not os.path.isfile(firmware):
            raise SessionError(f"firmware ELF {firmware!r} does not exist")
        import inspect

        accepts = inspect.signature(EmulatedArduino).parameters
        kw: dict[str, Any] = {}
        for name, value, what in (("lockstep", lockstep, "real-time mode (--rate > 0)"),
                                  ("faults", faults, "--faults")):
            if name in accepts:
                kw[name] = value
            elif value not in (None, True):
                raise SessionError(f"--firmware: this emulator has no {what}; the Python "
                                   "model (without --firmware) has")
        return EmulatedArduino(firmware, plant, **kw)
    from rtcldl.robot.simdevice import SimulatedArduino

    kw = {} if protocol is None else {"protocol": protocol}
    return SimulatedArduino(plant, lockstep=lockstep, faults=faults, **kw)


def _learner(cfg: RobotConfig, checkpoint: str | None, resume: bool) -> Any:
    if resume:
        import rtcldl

        if not checkpoint or not os.path.isfile(checkpoint):
            raise SessionError(f"--resume: checkpoint {checkpoint!r} does not exist")
        lrn = rtcldl.ClosedLoopLearner.load(checkpoint)
        if lrn.filterbank.n_channels != cfg.n_predictors or lrn.network.n_outputs != cfg.n_outputs:
            raise SessionError(f"--resume: {checkpoint} holds a learner for "
                               f"{lrn.filterbank.n_channels} predictors, not {cfg.n_predictors}")
        return lrn
    return cfg.make_learner()


def calibrate_spin(link: Any, error: Any, cfg: RobotConfig, lockstep: bool,
                   clock: Any = time.monotonic, sleep: Any = time.sleep) -> dict[str, Any]:
    """Start-up calibration: turn once on the spot, record every sensor's min and max.

    The robot spins right at ``v0/2`` per wheel for one full turn (from the
    servo model), so each sensor crosses the line; the largest reading is
    taken as white and the smallest as black.
    """
    v = cfg.v0 / 2.0
    turns = 2.0 * np.pi / (2.0 * v / cfg.wheel_base)
    n = int(np.ceil(turns / cfg.dt))
    off = cfg.offset_us(v)
    readings = []
    next_t = clock()
    for _ in range(n):
        link.service()
        if link.sensors is not None:
            readings.append(link.sensors.values)
        seq = link.send_motor(off, -off)
        if lockstep and seq is not None:
            link.wait_ack(seq)
        else:
            next_t += cfg.dt
            sleep(max(0.0, next_t - clock()))
    seq = link.send_stop()
    if lockstep and seq is not None:
        link.wait_ack(seq)
    white, black = error.calibrate_from(np.array(readings))
    return {"calibration_ticks": n, "white": white.tolist(), "black": black.tolist()}


def _run(cfg: RobotConfig, port: str, camera: Any, lockstep: bool, *, steps: int | None,
         learner: Any, reflex_only: bool, log_dir: str | None, checkpoint: str | None,
         realtime: bool, calibrate: bool, online_calibration: bool,
         on_loop: Any = None) -> tuple[dict[str, Any], list[float]]:
    import cv2

    from rtcldl.robot import ticklog as TL
    from rtcldl.robot.link import SerialLink
    from rtcldl.robot.loop import RobotLoop
    from rtcldl.robot.predictors import FramePredictors, LightSensorError
    from rtcldl.robot.realtime import enter_realtime, warm_kernels

    warm_kernels(cfg)
    # One OpenCV thread: the pool's hand-offs wait for descheduled workers (measured: a
    # 0.5 ms preprocessing step took 2-3 ms on this loaded 2-core machine with the pool)
    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    predictors = FramePredictors(cfg)
    error = LightSensorError(cfg, online=online_calibration)
    link = SerialLink(port, cfg)
    report: dict[str, Any] = {}
    log = None
    restore = None
    try:
        link.connect()
        report["firmware"] = ".".join(map(str, link.hello.firmware))
        if calibrate:
            report["calibration"] = calibrate_spin(link, error, cfg, lockstep)
        camera.start()
        if log_dir is not None:
            path = TL.next_log_path(log_dir)
            init = path[:-len(".rlog")] + ".init.npz"
            if learner is not None and not reflex_only:
                learner.save(init)
            log = TL.TickLog(path, {"config": cfg.to_dict(), "lockstep": lockstep,
                                    "reflex_only": reflex_only or learner is None,
                                    "learner": os.path.basename(init) if learner is not None
                                    and not reflex_only else None,
                                    "white": error.white.tolist(), "black": error.black.tolist()},
                             cfg.n_predictors, cfg.n_sensors, time.monotonic, cfg.log_flush_s)
            report["log"] = path
        loop = RobotLoop(cfg, link, camera, predictors, error, learner, reflex_only=reflex_only,
                         lockstep=lockstep, log=log, checkpoint=checkpoint)
        if on_loop is not None:
            on_loop(loop)
        if realtime:
            report["realtime"], restore = enter_realtime()
            report["realtime"]["kernels_warmed"] = True
        summary = loop.run(steps)
    finally:
        cv2.setNumThreads(cv_threads)
        if restore is not None:
            restore()
        camera.close()
        link.close()
        if log is not None:
            log.close()
    summary.update(report)
    return summary, list(loop.stats.errors)


def run_sim(config: RobotConfig | None = None, *, steps: int = 3000, track: Any = "wavy",
            rate: float = 30.0, seed: int = 0, faults: Any = None, log_dir: str | None = None,
            checkpoint: str | None = None, resume: bool = False, reflex_only: bool = False,
            firmware: str | None = None, realtime: bool = False, reference: bool = True,
            calibrate: bool = False, engine: str = "kinematic", protocol: int | None = None,
            on_loop: Any = None) -> dict[str, Any]:
    """Run the loop against the simulated robot; see :mod:`rtcldl.robot.session`."""
    from rtcldl.robot.camera import CameraThread, DirectCamera, SyntheticCamera
    from rtcldl.robot.simdevice import SimPlant
    from rtcldl.sim import SimConfig, World, success_step

    cfg = config or RobotConfig()
    lockstep = rate == 0
    if not lockstep:
        cfg = cfg.replace(rate_hz=float(rate))
    world_cfg = SimConfig(dt=cfg.dt, wheel_base=cfg.wheel_base)

    def one(ref: bool) -> tuple[dict[str, Any], list[float]]:
        world = World(world_cfg, track=track, engine=engine, seed=seed)
        plant = SimPlant(world, cfg, seed=seed)
        plan = None if ref else faults
        device = make_device(plant, lockstep, plan, firmware, protocol)
        drop = plan.camera_dropouts if plan is not None else None
        source = SyntheticCamera(plant, dropouts=drop, fps=None if lockstep else cfg.rate_hz)
        cam = DirectCamera(source) if lockstep else CameraThread(source, max_age=2.5 * cfg.dt)
        learner = None if ref else _learner(cfg, checkpoint, resume)
        device.start()
        try:
            out, errs = _run(cfg, device.port, cam, lockstep, steps=steps, learner=learner,
                             reflex_only=ref or reflex_only, log_dir=None if ref else log_dir,
                             checkpoint=None if ref else checkpoint, realtime=realtime and not ref,
                             calibrate=calibrate, online_calibration=False,
                             on_loop=None if ref else on_loop)
        finally:
            device.close()
        if not ref:
            out["faults_injected"] = dict(getattr(device, "injected", {}))
            if plan is not None:
                out["faults_injected"]["camera"] = len(plan.camera_dropouts)
                out["faults_scheduled"] = plan.counts()
            out["sim_steps"] = plant.steps
        return out, errs

    # The simulated Arduino is a thread of this process: a short GIL switch interval keeps
    # each hand-over between it and the loop short (the default 5 ms dominated a tick).
    old_si = sys.getswitchinterval()
    sys.setswitchinterval(min(old_si, 5e-4))
    try:
        summary, errs = one(False)
        ref = ref_errs = None
        if reference:
            ref, ref_errs = one(True)
    finally:
        sys.setswitchinterval(old_si)
    summary.update({"mode": "sim", "lockstep": lockstep, "rate_hz": rate, "track": str(track),
                    "seed": seed, "learning_rate": cfg.learning_rate,
                    "propagation": cfg.propagation, "reflex_only": reflex_only})
    summary["reflex_rms_error"] = None
    summary["success_step"] = None
    if ref is not None:
        summary["reflex_rms_error"] = ref["rms_error"]
        summary["reflex_mean_abs_error"] = ref["mean_abs_error"]
        summary["reflex_stopped_reason"] = ref["stopped_reason"]
        if ref["mean_abs_error"]:
            summary["success_step"] = success_step(np.array(errs), ref["mean_abs_error"])
        if summary["rms_error"] is not None and ref["rms_error"]:
            summary["rms_ratio"] = summary["rms_error"] / ref["rms_error"]
    return summary


def run_hardware(config: RobotConfig, port: str, camera: Any, *, steps: int | None = None,
                 log_dir: str | None = None, checkpoint: str | None = None, resume: bool = False,
                 reflex_only: bool = False, realtime: bool = False, calibrate: bool = False,
                 online_calibration: bool = False, on_loop: Any = None) -> dict[str, Any]:
    """Run the loop on the real robot (``camera`` is a :class:`CameraSource`)."""
    from rtcldl.robot.camera import CameraThread

    learner = _learner(config, checkpoint, resume)
    cam = CameraThread(camera, max_age=2.5 * config.dt)
    summary, _ = _run(config, port, cam, False, steps=steps, learner=learner,
                      reflex_only=reflex_only, log_dir=log_dir, checkpoint=checkpoint,
                      realtime=realtime, calibrate=calibrate,
                      online_calibration=online_calibration, on_loop=on_loop)
    summary.update({"mode": "hardware", "port": port, "reflex_rms_error": None,
                    "success_step": None})
    return summary

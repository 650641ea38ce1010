"""``rtcldl robot``: run the real robot, the same loop against the simulated one, or replay a log."""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from typing import Any

_KEYS = ("ticks", "rms_error", "reflex_rms_error", "success_step", "overruns", "tick_ms_p50",
         "tick_ms_p99", "period_jitter_ms_p99", "frames_dropped", "link_errors", "reconnects",
         "stopped_reason")


def _number(lo: float, hi: float = math.inf, integer: bool = False):
    def parse(text: str) -> Any:
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if integer else 'a number'}, "
                                             f"got {text!r}") from None
        if not (lo <= v <= hi) or (not integer and not math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"expected a value in [{lo:g}, {hi:g}], got {text!r}")
        return v
    return parse


def register(subparsers: Any) -> None:
    """Add the ``robot`` subcommand."""
    p = subparsers.add_parser(
        "robot", help="run the robot (hardware, or --sim), or replay a log",
        description="Run the closed-loop deep learning loop on the real robot (a camera and an "
                    "Arduino Nano on a serial port), or the same loop against the simulated robot "
                    "(--sim: synthetic camera, simulated Arduino over a pty), or replay a tick log "
                    "(--replay). See the README, 'Run the robot'.")
    where = p.add_argument_group("what to run")
    where.add_argument("--sim", action="store_true", help="run against the simulated robot")
    where.add_argument("--port", help="serial port of the Arduino (hardware), e.g. /dev/ttyUSB0")
    where.add_argument("--camera", default="0",
                       help="camera device index or stream URL (hardware; default 0)")
    where.add_argument("--video", help="replay a video file as the camera (hardware loop)")
    where.add_argument("--replay", metavar="LOG", help="replay a tick log (.rlog or log directory)")
    where.add_argument("--firmware", metavar="ELF",
                       help="--sim with the real firmware in the emulator instead of the Python model")
    run = p.add_argument_group("the run")
    run.add_argument("--steps", type=_number(1, integer=True), default=None,
                     help="ticks to run (default: 3000 with --sim, until stopped on hardware)")
    run.add_argument("--rate", type=_number(0, 1000), default=30.0,
                     help="loop rate in Hz (default 30); with --sim, 0 runs in lockstep")
    run.add_argument("--track", default="wavy", help="--sim track: wavy, oval, twisty or a CSV file")
    run.add_argument("--engine", choices=("kinematic", "dynamic"), default="kinematic")
    run.add_argument("--seed", type=_number(0, integer=True), default=0, help="world and network seed")
    run.add_argument("--learning-rate", type=_number(0), default=None, help="eta (default 0.2)")
    run.add_argument("--propagation", choices=("local", "backprop"), default=None,
                     help="error propagation (default local, as on the paper's robot)")
    run.add_argument("--reflex-only", action="store_true", help="no learning: the reflex alone")
    run.add_argument("--realtime", action="store_true",
                     help="SCHED_FIFO, pin to a core, gc frozen (each if permitted; reported)")
    run.add_argument("--calibrate", action="store_true",
                     help="start-up calibration: spin once on the spot, take each sensor's range")
    run.add_argument("--faults", choices=("none", "random"), default="none",
                     help="--sim: inject random link drops, garbage, stalls, camera dropouts")
    run.add_argument("--fault-seed", type=_number(0, integer=True), default=0)
    run.add_argument("--no-reference", action="store_true",
                     help="--sim: skip the reflex-only reference run")
    out = p.add_argument_group("state and output")
    out.add_argument("--log", metavar="DIR", help="write the per-tick log into DIR")
    out.add_argument("--checkpoint", metavar="PATH", help="save the weights here (atomically)")
    out.add_argument("--checkpoint-every", type=_number(0.01), default=10.0, metavar="S",
                     help="seconds between checkpoints (default 10; one is always written at exit)")
    out.add_argument("--resume", action="store_true", help="continue from --checkpoint")
    out.add_argument("--json", action="store_true", help="print the summary as JSON")
    view = p.add_argument_group("live view (README, 'Watch the loop in a browser')")
    view.add_argument("--view", metavar="[HOST:]PORT",
                      help="serve a live view of the loop (default host 127.0.0.1)")
    view.add_argument("--view-token", metavar="TOKEN",
                      help="enable the view's stop button for requests carrying TOKEN")
    view.add_argument("--view-every", type=_number(1, 10000), default=100.0, metavar="MS",
                      help="loop time between view snapshots (default 100 ms)")
    view.add_argument("--speed", type=_number(0, 1e6), default=1.0,
                      help="--replay with --view: times the logged rate (default 1; 0: flat out)")
    p.set_defaults(func=run_command)


def _config(args: argparse.Namespace) -> Any:
    from rtcldl.robot.config import RobotConfig

    kw: dict[str, Any] = {"seed": args.seed, "checkpoint_every_s": args.checkpoint_every}
    if args.learning_rate is not None:
        kw["learning_rate"] = args.learning_rate
    if args.propagation is not None:
        kw["propagation"] = args.propagation
    if args.rate > 0:
        kw["rate_hz"] = args.rate
    return RobotConfig(**kw)


def _print(summary: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, indent=2, sort_keys=True, default=str))
        return
    for k in _KEYS + ("identical", "mismatches", "log", "realtime", "faults_injected"):
        if k in summary:
            print(f"{k:>22}: {summary[k]}")


def _open_view(args: argparse.Namespace) -> Any:
    if not args.view:
        if args.view_token:
            raise ValueError("--view-token needs --view")
        return None
    from rtcldl.robot.view import open_view

    return open_view(args.view, args.view_token)


def _replay(args: argparse.Namespace, view: Any) -> int:
    from rtcldl.robot.replay import replay

    obs = None
    try:
        if view is not None:
            from rtcldl.robot import ticklog as TL
            from rtcldl.robot.config import RobotConfig
            from rtcldl.robot.replay import resolve_log
            from rtcldl.robot.view import ReplayObserver

            log = TL.read_log(resolve_log(args.replay))
            obs = ReplayObserver(RobotConfig.from_dict(log.header["config"]), len(log.records),
                                 speed=args.speed, interval_s=args.view_every / 1e3,
                                 lockstep=bool(log.header.get("lockstep")))
            view.hub.attach(obs)
        rep = replay(args.replay, observer=obs)
    except (OSError, ValueError) as exc:
        print(f"rtcldl robot --replay: {exc}", file=sys.stderr)
        return 1
    except RuntimeError as exc:  # ReplayStopped: the view's stop button
        print(f"rtcldl robot --replay: {exc}", file=sys.stderr)
        return 0
    finally:
        if obs is not None:
            obs.finished = True
    _print(rep, args.json)
    return 0 if rep["identical"] else 3


def run_command(args: argparse.Namespace) -> int:
    try:
        view = _open_view(args)
    except (ValueError, OSError) as exc:
        print(f"rtcldl robot: {exc}", file=sys.stderr)
        return 2
    try:
        if args.replay:
            return _replay(args, view)
        return _run(args, view)
    finally:
        if view is not None:
            view.close()


def _run(args: argparse.Namespace, view: Any) -> int:
    if not args.sim and not args.port:
        print("rtcldl robot: give --port (hardware), --sim or --replay", file=sys.stderr)
        return 2
    if args.resume and not args.checkpoint:
        print("rtcldl robot: --resume needs --checkpoint PATH", file=sys.stderr)
        return 2
    from rtcldl.robot.camera import CameraError
    from rtcldl.robot.link import ConnectError, VersionMismatch
    from rtcldl.robot.predictors import CalibrationError
    from rtcldl.robot.session import SessionError, run_hardware, run_sim
    from rtcldl.sim import TrackError

    cfg = _config(args)
    loops: list[Any] = []

    on_loop: Any = loops.append
    if view is not None:
        from rtcldl.robot.view import attach_loop

        def on_loop(lp: Any) -> None:
            loops.append(lp)
            attach_loop(view, lp, args.view_every / 1e3)

    def on_signal(signum: int, frame: Any) -> None:
        for lp in loops:
            lp.request_stop("signal")

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if args.sim:
            from rtcldl.robot.simfaults import FaultPlan

            steps = args.steps or 3000
            plan = FaultPlan.random(steps, seed=args.fault_seed) if args.faults == "random" else None
            summary = run_sim(cfg, steps=steps, track=args.track, rate=args.rate, seed=args.seed,
                              faults=plan, log_dir=args.log, checkpoint=args.checkpoint,
                              resume=args.resume, reflex_only=args.reflex_only,
                              firmware=args.firmware, realtime=args.realtime,
                              reference=not args.no_reference and not args.reflex_only,
                              calibrate=args.calibrate, engine=args.engine,
                              on_loop=on_loop)
        else:
            from rtcldl.robot.camera import OpenCVCamera, VideoFileCamera

            if args.video:
                cam = VideoFileCamera(args.video, loop=True)
            else:
                dev: Any = int(args.camera) if args.camera.isdigit() else args.camera
                cam = OpenCVCamera(dev)
            summary = run_hardware(cfg, args.port, cam, steps=args.steps, log_dir=args.log,
                                   checkpoint=args.checkpoint, resume=args.resume,
                                   reflex_only=args.reflex_only, realtime=args.realtime,
                                   calibrate=args.calibrate, on_loop=on_loop)
    except (VersionMismatch, ConnectError, CameraError, SessionError, CalibrationError,
            TrackError) as exc:
        print(f"rtcldl robot: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"rtcldl robot: {exc}", file=sys.stderr)
        return 1
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    _print(summary, args.json)
    return 0

"""The simulated robot behind a simulated Arduino, speaking PROTOCOL.md over a real pty.

:class:`SimPlant` is the robot body: a :class:`rtcldl.sim.World` driven by
servo pulses, with a row of light sensors under it that give raw 10-bit
counts.  :class:`SimulatedArduino` is a Python model of the firmware that
owns the master side of a pty pair; the host opens :attr:`SimulatedArduino.port`
with pyserial exactly as it opens a real Nano.  The real firmware, run in
simavr, plays the same role (``rtcldl.robot.emulator.EmulatedArduino``, same
``port`` / ``start()`` / ``close()`` interface and the same ``SimPlant``).

The body (:class:`SimPlant`, with its count and servo models) lives in
:mod:`rtcldl.robot.simplant` and is re-exported here.
"""
from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections import Counter
from typing import Any, Callable

from rtcldl.robot import protocol as P
from rtcldl.robot.simfaults import FaultPlan
from rtcldl.robot.simplant import STOP_PULSE_US, SimPlant

__all__ = ["SimPlant", "SimulatedArduino", "STOP_PULSE_US", "FIRMWARE_VERSION"]

FIRMWARE_VERSION = (1, 0, 0)
COMMAND_TIMEOUT_S = 0.2


class SimulatedArduino:
    """A Python model of the firmware on the master side of a pty pair.

    Parameters
    ----------
    plant : SimPlant
        The body it drives and reads.
    lockstep : bool
        True (``--rate 0``): the world advances once per ``MOTOR``; the answer
        carries the counts read when the command arrived (before the step), so
        the host's ``E`` is one tick old, as on the real robot.  False: the world
        advances every ``plant.dt`` on ``clock``.
    faults : FaultPlan or None
        Faults to inject (by ``MOTOR`` count), see :mod:`rtcldl.robot.simfaults`.
    protocol : int
        The protocol version it claims (tests give a wrong one).
    clock : callable
        Monotonic seconds for the command timeout, heartbeats and real-time steps.
    report_period_ms : int
        Heartbeat period of ``SENSORS`` when nothing else was sent.

    Attributes
    ----------
    port : str
        Path the host opens (a symlink to the current pty slave; an unplug
        fault removes it and a re-plug points it at a new pty).
    injected : Counter
        Faults injected so far, by kind.
    """

    def __init__(self, plant: SimPlant, *, lockstep: bool = True, faults: FaultPlan | None = None,
                 protocol: int = P.PROTOCOL_VERSION, clock: Callable[[], float] = time.monotonic,
                 report_period_ms: int = 100):
        import tempfile

        self.plant = plant
        self.lockstep = bool(lockstep)
        self.faults = faults or FaultPlan([])
        self.protocol = int(protocol)
        self.clock = clock
        self.report_period_ms = int(report_period_ms)
        self.injected: Counter[str] = Counter()
        self.motors = 0
        self._dir = tempfile.mkdtemp(prefix="rtcldl-sim-")
        self.port = os.path.join(self._dir, "tty")
        self._master = self._slave = -1
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._pending: list[tuple[str, dict]] = []
        self._lock = threading.Lock()
        self._mute_until = 0.0
        self._unplug_until = 0.0
        self._plug()
        self._power_up(wdt=False)

    # ------------------------------------------------------------- the pty
    def _plug(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)   # no echo, no line discipline before the host opens it
        os.set_blocking(self._master, False)
        tmp = self.port + ".new"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(self._slave), tmp)
        os.replace(tmp, self.port)
        self._decoder = P.FrameDecoder(check_type=False)

    def _unplug(self) -> None:
        if os.path.lexists(self.port):
            os.unlink(self.port)
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    # ------------------------------------------------------------ firmware state
    def _power_up(self, wdt: bool) -> None:
        self.linked = False
        self.seq = 0
        self.ack = 0
        self.rx_errors = 0
        self.status = P.ST_WDT_RESET if wdt else 0
        self._rx_error_flag = False
        self.trims = (0, 0)
        self.n_report = self.plant.n_sensors
        self.average = 4
        self.plant.set_pulses(STOP_PULSE_US, STOP_PULSE_US)
        now = self.clock()
        self._last_motor = now
        self._last_sent = now
        self._next_step = now + self.plant.dt
        if self._master >= 0:
            self._write(b"\x00")
            self._send(P.hello(self._next_seq(), self.protocol, FIRMWARE_VERSION,
                               self.plant.n_sensors, self.report_period_ms))

    def _next_seq(self) -> int:
        s = self.seq
        self.seq = (self.seq + 1) & 0xFF
        return s

    def _write(self, data: bytes) -> None:
        if self._master < 0:
            return
        try:
            os.write(self._master, data)
        except (BlockingIOError, OSError):
            pass  # host not reading: bytes are lost, as on a real UART

    def _send(self, frame: bytes) -> None:
        frame = self.faults.outgoing(self, frame)
        self._write(frame)
        self._last_sent = self.clock()

    def _send_sensors(self, counts: Any = None) -> None:
        st = self.status | (P.ST_LINKED if self.linked else 0)
        if self._rx_error_flag:
            st |= P.ST_RX_ERROR
            self._rx_error_flag = False
        vals = (self.plant.sensor_counts() if counts is None else counts)[:self.n_report]
        self._send(P.sensors(self._next_seq(), self.ack, st, self.rx_errors, vals))
        self.status &= ~P.ST_WDT_RESET  # reported once (PROTOCOL.md)

    def _stop_servos(self) -> None:
        self.plant.set_pulses(STOP_PULSE_US + self.trims[0], STOP_PULSE_US + self.trims[1])
        self.status &= ~P.ST_DRIVING

    def _rx_error(self) -> None:
        self.rx_errors = min(self.rx_errors + 1, 65535)
        self._rx_error_flag = True

    def _handle(self, f: P.Frame) -> None:
        if not P.payload_ok(f.type, f.payload) and f.type in (P.HELLO_REQ, P.MOTOR, P.STOP, P.CONFIG):
            self._rx_error()
            self._send(P.error(self._next_seq(), P.ERR_BAD_LENGTH, f.type))
            return
        if f.type == P.HELLO_REQ:
            if f.payload[0] != self.protocol:
                self._send(P.hello(self._next_seq(), self.protocol, FIRMWARE_VERSION,
                                   self.plant.n_sensors, self.report_period_ms))
                self._send(P.error(self._next_seq(), P.ERR_VERSION, f.payload[0]))
                return
            self.linked, self.seq, self.rx_errors, self.ack = True, 0, 0, 0
            # PROTOCOL.md: WDT_RESET stays until a SENSORS has carried it, TIMEOUT until a MOTOR
            self._stop_servos()
            self._send(P.hello(self._next_seq(), self.protocol, FIRMWARE_VERSION,
                               self.plant.n_sensors, self.report_period_ms))
            return
        if f.type not in (P.MOTOR, P.STOP, P.CONFIG):
            self._rx_error()
            self._send(P.error(self._next_seq(), P.ERR_UNKNOWN_TYPE, f.type))
            return
        if not self.linked:
            self._send(P.error(self._next_seq(), P.ERR_NOT_LINKED, f.type))
            return
        if f.type == P.MOTOR:
            left, right = P._S16.unpack(f.payload)
            left = max(-200, min(200, left))
            right = max(-200, min(200, right))
            pl = max(1300, min(1700, STOP_PULSE_US + self.trims[0] + left))
            pr = max(1300, min(1700, STOP_PULSE_US + self.trims[1] - right))
            self.plant.set_pulses(pl, pr)
            self.status = (self.status | P.ST_DRIVING) & ~(P.ST_TIMEOUT | P.ST_HOST_STOP)
            self._last_motor = self.clock()
            self.ack = f.seq
            self.motors += 1
            if self.lockstep:
                # The answer carries what the sensors read when the command arrived; the
                # robot then moves for dt (as the emulated firmware does: it cannot report
                # a light level the robot has not reached yet).
                before = self.plant.sensor_counts()
                self.plant.advance()
                self._send_sensors(before)
                return
        elif f.type == P.STOP:
            self._stop_servos()
            self.status |= P.ST_HOST_STOP
            self.ack = f.seq
        else:
            tl, tr, n, avg = P._CONFIG.unpack(f.payload)
            bad = [not -100 <= tl <= 100, not -100 <= tr <= 100, not 1 <= n <= self.plant.n_sensors,
                   not 1 <= avg <= 16]
            if any(bad):
                self._send(P.error(self._next_seq(), P.ERR_BAD_VALUE, bad.index(True)))
                return
            self.trims, self.n_report, self.average = (tl, tr), n, avg
            self.ack = f.seq
        self._send_sensors()

    # ------------------------------------------------------------ the thread
    def inject(self, kind: str, **params: Any) -> None:
        """Inject a fault now (from any thread); see :mod:`rtcldl.robot.simfaults`."""
        with self._lock:
            self._pending.append((kind, params))

    def start(self) -> "SimulatedArduino":
        """Run the firmware model in a daemon thread."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="SimulatedArduino", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread, close the pty and remove the port link."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._unplug()
        try:
            os.rmdir(self._dir)
        except OSError:
            pass

    def __enter__(self) -> "SimulatedArduino":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                pending, self._pending = self._pending, []
            for kind, params in pending:
                self.faults.apply(self, kind, params)
            now = self.clock()
            if self._master < 0:  # unplugged
                if now >= self._unplug_until:
                    self._plug()
                    self._power_up(wdt=False)
                else:
                    self._stop.wait(0.005)
                continue
            r, _, _ = select.select([self._master], [], [], 0.005)
            data = b""
            if r:
                try:
                    data = os.read(self._master, 4096)
                except (BlockingIOError, OSError):
                    data = b""
            now = self.clock()
            if now < self._mute_until:
                continue  # link drop: bytes vanish both ways
            if data:
                n_err = self._decoder.n_errors
                frames = self._decoder.feed(data)
                for _ in range(self._decoder.n_errors - n_err):
                    self._rx_error()
                for f in frames:
                    if f.type == P.MOTOR and self.linked:
                        if self.faults.before_motor(self, f):
                            break  # the fault consumed the frame (and maybe the rest)
                    self._handle(f)
            now = self.clock()
            if (self.status & P.ST_DRIVING) and now - self._last_motor > COMMAND_TIMEOUT_S:
                self._stop_servos()
                self.status |= P.ST_TIMEOUT
            if not self.lockstep and now >= self._next_step:
                self.plant.advance()
                self._next_step = max(self._next_step + self.plant.dt, now - self.plant.dt)
            if self.linked and now - self._last_sent >= self.report_period_ms / 1000.0:
                self._send_sensors()

"""The host's serial link to the motor controller (PROTOCOL.md, "Host behaviour").

:class:`SerialLink` is a non-blocking state machine driven by the loop:
:meth:`SerialLink.service` reads whatever bytes have arrived, decodes them,
and moves between three states:

* ``"linked"``: ``HELLO`` received with the right protocol version; ``MOTOR``
  and ``STOP`` may be sent.  No frame for ``link_timeout_s`` (300 ms; cause
  ``silence``), no acknowledgement of a command for as long although reports
  keep coming (``no_ack``: the device no longer hears the host), the port
  failing (``port_gone``), an unsolicited ``HELLO`` or ``ERROR NOT_LINKED``
  (``device_reset``) -> ``"lost"`` or ``"handshake"``, counted by cause in
  ``losses``.
* ``"lost"``: port closed; it is re-opened after a back-off of 0.1 s doubling
  to 2 s.  No command is sent (the firmware's command timeout has stopped the
  motors).
* ``"handshake"``: a lone ``0x00`` then ``HELLO_REQ`` every 250 ms until a
  ``HELLO`` arrives; after ``connect_timeout_s`` the port is closed again.

A ``HELLO`` (or ``ERROR VERSION``) naming another protocol version raises
:class:`VersionMismatch`, which names both versions.  Dropped frames are
counted by :class:`ProtocolError` kind in ``errors``.
"""
from __future__ import annotations

import collections
import select
import time
from collections import Counter
from typing import Any, Callable

from rtcldl.robot import protocol as P
from rtcldl.robot.config import RobotConfig

__all__ = ["SerialLink", "VersionMismatch", "ConnectError", "open_serial"]


class VersionMismatch(RuntimeError):
    """The device speaks another protocol version; the host refuses to start."""

    def __init__(self, host: int, device: int):
        super().__init__(f"protocol version mismatch: host speaks version {host}, "
                         f"device (firmware) speaks version {device}; update one of them")
        self.host, self.device = host, device


class ConnectError(RuntimeError):
    """No HELLO from the device within the connect timeout."""


def open_serial(port: str) -> Any:
    """Open ``port`` with pyserial at 115200 8N1, non-blocking reads."""
    import serial

    # write_timeout=0: pyserial's timed write raises "Write timeout" whenever the call itself
    # took longer than the timeout (a descheduled thread), even though every byte was written
    return serial.Serial(port, P.BAUDRATE, timeout=0, write_timeout=0)


class SerialLink:
    """A supervised link to a device behind a serial port.

    Parameters
    ----------
    port : str
        Serial port path (``/dev/ttyUSB0``, a pty, ...).
    config : RobotConfig
        Timeouts and back-off.
    clock : callable
        Monotonic seconds (injectable).
    opener : callable
        ``opener(port) -> serial-like`` (default :func:`open_serial`).
    """

    def __init__(self, port: str, config: RobotConfig | None = None, *,
                 clock: Callable[[], float] = time.monotonic,
                 opener: Callable[[str], Any] = open_serial):
        self.port = port
        self.config = config or RobotConfig()
        self.clock = clock
        self.opener = opener
        self.state = "lost"
        self.ser: Any = None
        self.seq = 0
        self.hello: P.Hello | None = None
        self.sensors: P.Sensors | None = None
        self.sensor_reports = 0
        self.errors: Counter[str] = Counter()
        self.losses: Counter[str] = Counter()
        self.device_errors: Counter[int] = Counter()
        self.status_seen = 0
        self.reconnects = 0
        self.links = 0
        self.tx_short = 0
        self.last_loss = ""
        # commands not yet acknowledged: a device that still reports but no longer hears us
        # (its ack stops following our commands) is as lost as a silent one
        self._first_unacked: float | None = None
        self._recent: collections.deque[int] = collections.deque(maxlen=16)
        self.last_rx = 0.0
        self._backoff = self.config.backoff_min_s
        self._next_try = 0.0
        self._hs_start = 0.0
        self._next_hello = 0.0
        self._decoder = P.FrameDecoder(on_error=lambda e: self.errors.update((e.kind,)))

    # ------------------------------------------------------------------ status
    @property
    def linked(self) -> bool:
        return self.state == "linked"

    @property
    def link_errors(self) -> int:
        """Frames from the device dropped by the host's decoder."""
        return sum(self.errors.values())

    # ----------------------------------------------------------------- sending
    def _write(self, frame: bytes) -> bool:
        try:
            n = self.ser.write(frame)
            if n is not None and n < len(frame):  # output buffer full: the device is not reading
                m = self.ser.write(frame[n:])
                if m is None or n + m < len(frame):
                    self.tx_short += 1
                    self.ser.write(b"\x00")  # end the partial frame; the device drops it
            return True
        except Exception as exc:  # noqa: BLE001 - pyserial raises SerialException/OSError/...
            self._lose("port_gone", exc)
            return False

    def _next_seq(self) -> int:
        s = self.seq
        self.seq = (self.seq + 1) & 0xFF
        return s

    def _sent(self, seq: int) -> int:
        if self._first_unacked is None:
            self._first_unacked = self.clock()
        self._recent.append(seq)
        return seq

    def send_motor(self, left_us: int, right_us: int) -> int | None:
        """Send ``MOTOR`` (offsets in us, + = forward); its seq, or None when not linked."""
        if not self.linked:
            return None
        s = self._next_seq()
        return self._sent(s) if self._write(P.motor(s, left_us, right_us)) else None

    def send_stop(self) -> int | None:
        """Send ``STOP``; its seq, or None when not linked."""
        if not self.linked:
            return None
        s = self._next_seq()
        return self._sent(s) if self._write(P.stop(s)) else None

    # ----------------------------------------------------------------- receive
    def _lose(self, cause: str, exc: Exception | None = None) -> None:
        self.losses[cause] += 1
        self.last_loss = cause if exc is None else f"{cause}: {exc}"
        self._close_port()
        self.state = "lost"
        self._next_try = self.clock() + self._backoff
        self._backoff = min(self._backoff * 2.0, self.config.backoff_max_s)

    def _close_port(self) -> None:
        if self.ser is not None:
            try:
                self.ser.close()
            except Exception:  # noqa: BLE001 - closing a vanished port may fail; it is gone anyway
                pass
        self.ser = None
        self._decoder.reset()

    def _start_handshake(self, now: float) -> None:
        self._first_unacked = None
        self._recent.clear()
        self.state = "handshake"
        self._hs_start = now
        self._next_hello = now
        self.seq = 0

    def _read(self) -> bytes:
        try:
            n = self.ser.in_waiting
            return self.ser.read(n) if n else b""
        except Exception as exc:  # noqa: BLE001
            self._lose("port_gone", exc)
            return b""

    def _on_message(self, msg: Any, now: float) -> None:
        if isinstance(msg, P.Hello):
            if msg.protocol != P.PROTOCOL_VERSION:
                raise VersionMismatch(P.PROTOCOL_VERSION, msg.protocol)
            if self.state == "handshake" and msg.seq == 0:
                self.hello = msg
                self.state = "linked"
                self.links += 1
                if self.links > 1:
                    self.reconnects += 1
                self._backoff = self.config.backoff_min_s
                self.sensors = None  # anything from before the link is stale
                self.send_stop()     # the answer is a fresh SENSORS; servos stay stopped
            elif self.state == "linked":
                self.losses["device_reset"] += 1  # a boot HELLO: the device restarted
                self._start_handshake(now)
        elif isinstance(msg, P.Sensors):
            if self.state == "linked":
                if msg.ack in self._recent:
                    self._first_unacked = None
                    self._recent.clear()
                self.sensors = msg
                self.sensor_reports += 1
                self.status_seen |= msg.status
        elif isinstance(msg, P.DeviceError):
            self.device_errors[msg.code] += 1
            if msg.code == P.ERR_VERSION:
                raise VersionMismatch(P.PROTOCOL_VERSION, self.hello.protocol if self.hello else -1)
            if msg.code == P.ERR_NOT_LINKED and self.state == "linked":
                self.losses["device_reset"] += 1
                self._start_handshake(now)

    def service(self, now: float | None = None) -> None:
        """Read, decode and supervise; never blocks (except a port open on re-connect)."""
        now = self.clock() if now is None else now
        if self.state == "lost":
            if now < self._next_try:
                return
            try:
                self.ser = self.opener(self.port)
            except Exception:  # noqa: BLE001 - port absent (unplugged) or busy
                self._lose_again()
                return
            self._decoder.reset()
            self._start_handshake(now)
        data = self._read()
        if self.ser is None:
            return
        if data:
            for f in self._decoder.feed(data):
                self.last_rx = now
                try:
                    msg = P.parse_device_message(f)
                except ValueError:
                    self.errors["unknown_type"] += 1  # a host-side type from the device
                    continue
                self._on_message(msg, now)
        if self.state == "handshake":
            if now - self._hs_start >= self.config.connect_timeout_s:
                self._lose("no_hello")
            elif now >= self._next_hello:
                if self._write((b"\x00" if now == self._hs_start else b"") + P.hello_req(0)):
                    self._next_hello = now + self.config.hello_interval_s
                    self.last_rx = now
        elif self.state == "linked":
            if now - self.last_rx > self.config.link_timeout_s:
                self._lose("silence")
            elif self._first_unacked is not None and \
                    now - self._first_unacked > self.config.link_timeout_s:
                self._lose("no_ack")

    def _lose_again(self) -> None:
        self._next_try = self.clock() + self._backoff
        self._backoff = min(self._backoff * 2.0, self.config.backoff_max_s)

    # ------------------------------------------------------------------ waiting
    def wait(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for bytes (select on the port's descriptor)."""
        if self.ser is None:
            time.sleep(min(timeout, 0.005))
            return
        try:
            select.select([self.ser.fileno()], [], [], timeout)
        except Exception:  # noqa: BLE001 - no descriptor, or it vanished
            time.sleep(min(timeout, 0.005))

    def connect(self, timeout: float | None = None) -> P.Hello:
        """Open and handshake, waiting up to ``timeout`` (default ``connect_timeout_s``)."""
        timeout = self.config.connect_timeout_s if timeout is None else timeout
        end = self.clock() + timeout
        while not self.linked:
            self.service()
            if self.linked:
                break
            if self.clock() >= end:
                raise ConnectError(f"no HELLO from the device on {self.port} within {timeout:g} s")
            self.wait(0.01)
        return self.hello

    def wait_ack(self, seq: int) -> P.Sensors | None:
        """Wait until a ``SENSORS`` acknowledges ``seq`` (lockstep); None if the link drops.

        Bounded by the link supervision: silence for ``link_timeout_s`` ends it.
        """
        reports = self.sensor_reports
        while True:
            self.service()
            if not self.linked:
                return None
            s = self.sensors
            if s is not None and self.sensor_reports != reports and s.ack == seq:
                return s
            self.wait(0.02)

    def close(self) -> None:
        """Send ``STOP`` (when linked) and close the port."""
        if self.linked:
            self.send_stop()
            try:
                self.ser.flush()
            except Exception:  # noqa: BLE001
                pass
        self._close_port()
        self.state = "lost"

"""The host side of the rtcldl serial protocol, version 1 (``firmware/PROTOCOL.md``).

A frame on the wire is ``COBS(body) 0x00`` with::

    body = type (u8) | seq (u8) | payload (0..56 bytes) | CRC-16/XMODEM (u16, big-endian)

The CRC (polynomial 0x1021, initial value 0, no reflection, no final XOR:
``binascii.crc_hqx(data, 0)``) covers ``type | seq | payload``.  Multi-byte
payload fields are little-endian.  Every message type has one exact payload
length.  :func:`encode_frame` builds a frame, :func:`decode_frame` checks one,
and :class:`FrameDecoder` cuts a byte stream into frames, drops bad ones with
a reason (a :class:`ProtocolError` kind) and resynchronises at the next zero.

This module is pure Python (``binascii`` and the ``cobs`` package); both the
host link and the simulated device use it.
"""
from __future__ import annotations

import binascii
import struct
from collections import Counter
from dataclasses import dataclass
from typing import Callable, Iterable

from cobs import cobs as _cobs

__all__ = [
    "PROTOCOL_VERSION", "BAUDRATE", "MAX_BODY", "MIN_BODY", "MAX_ENCODED", "MAX_SENSORS",
    "HELLO_REQ", "MOTOR", "STOP", "CONFIG", "HELLO", "SENSORS", "ERROR", "TYPE_NAMES",
    "ST_LINKED", "ST_DRIVING", "ST_TIMEOUT", "ST_HOST_STOP", "ST_WDT_RESET", "ST_RX_ERROR",
    "ERR_UNKNOWN_TYPE", "ERR_BAD_LENGTH", "ERR_VERSION", "ERR_NOT_LINKED", "ERR_BAD_VALUE",
    "MOTOR_LIMIT_US", "ProtocolError", "ERROR_KINDS", "Frame", "Hello", "Sensors", "DeviceError",
    "crc16", "encode_body", "encode_frame", "decode_body", "decode_frame", "payload_ok",
    "FrameDecoder", "hello_req", "motor", "stop", "config", "hello", "sensors", "error",
    "parse_device_message",
]

PROTOCOL_VERSION = 1
BAUDRATE = 115200
MIN_BODY = 4            # type, seq, crc
MAX_BODY = 60           # 56 payload bytes
MAX_ENCODED = 61        # COBS adds one byte to a body of <= 254 bytes
MAX_SENSORS = 25        # SENSORS payload 5 + 2n <= 56
MOTOR_LIMIT_US = 200    # the firmware clamps MOTOR offsets to +/-200 us

# message types
HELLO_REQ, MOTOR, STOP, CONFIG = 0x01, 0x02, 0x03, 0x04
HELLO, SENSORS, ERROR = 0x81, 0x82, 0x83
TYPE_NAMES = {HELLO_REQ: "HELLO_REQ", MOTOR: "MOTOR", STOP: "STOP", CONFIG: "CONFIG",
              HELLO: "HELLO", SENSORS: "SENSORS", ERROR: "ERROR"}
_FIXED_LENGTH = {HELLO_REQ: 1, MOTOR: 4, STOP: 0, CONFIG: 6, HELLO: 6, ERROR: 2}

# SENSORS status flags
ST_LINKED, ST_DRIVING, ST_TIMEOUT = 0x01, 0x02, 0x04
ST_HOST_STOP, ST_WDT_RESET, ST_RX_ERROR = 0x08, 0x10, 0x20

# ERROR codes
ERR_UNKNOWN_TYPE, ERR_BAD_LENGTH, ERR_VERSION, ERR_NOT_LINKED, ERR_BAD_VALUE = 1, 2, 3, 4, 5

#: Every reason a frame can be dropped (``ProtocolError.kind``).
ERROR_KINDS = ("too_long", "cobs", "short", "crc", "unknown_type", "bad_length")


class ProtocolError(ValueError):
    """A received frame was dropped.

    Attributes
    ----------
    kind : str
        One of :data:`ERROR_KINDS`: ``"too_long"`` (more than 61 bytes before
        the delimiter), ``"cobs"`` (invalid COBS), ``"short"`` (body under 4
        bytes), ``"crc"`` (CRC mismatch), ``"unknown_type"`` or
        ``"bad_length"`` (wrong payload length for the type).
    data : bytes
        The offending bytes (the encoded frame, or the body once decoded; at
        most the first 64 bytes of an over-long frame).
    """

    def __init__(self, kind: str, message: str, data: bytes = b""):
        super().__init__(f"{kind}: {message}")
        self.kind = kind
        self.data = bytes(data)


@dataclass(frozen=True)
class Frame:
    """A checked frame: ``type``, ``seq`` and the raw ``payload``."""

    type: int
    seq: int
    payload: bytes

    @property
    def name(self) -> str:
        return TYPE_NAMES.get(self.type, f"0x{self.type:02x}")


def crc16(data: bytes) -> int:
    """CRC-16/XMODEM of ``data`` (check value 0x31C3 for ``b"123456789"``)."""
    return binascii.crc_hqx(data, 0)


def payload_ok(type_: int, payload: bytes) -> bool:
    """Whether ``payload`` has the exact length the message ``type_`` requires."""
    n = _FIXED_LENGTH.get(type_)
    if n is not None:
        return len(payload) == n
    if type_ == SENSORS:
        return len(payload) >= 5 and len(payload) == 5 + 2 * payload[4]
    return False


def encode_body(type_: int, seq: int, payload: bytes = b"") -> bytes:
    """``type | seq | payload | crc`` (no COBS, no delimiter)."""
    if not (0 <= type_ <= 255 and 0 <= seq <= 255):
        raise ValueError(f"type and seq must be bytes (0..255), got {type_}, {seq}")
    if len(payload) > MAX_BODY - MIN_BODY:
        raise ValueError(f"payload must be at most {MAX_BODY - MIN_BODY} bytes, got {len(payload)}")
    head = bytes((type_, seq)) + bytes(payload)
    return head + crc16(head).to_bytes(2, "big")


def encode_frame(type_: int, seq: int, payload: bytes = b"") -> bytes:
    """The wire frame ``COBS(body) 0x00``."""
    return _cobs.encode(encode_body(type_, seq, payload)) + b"\x00"


def decode_body(body: bytes, *, check_type: bool = True) -> Frame:
    """Check a decoded body (CRC, then type and payload length).

    Raises
    ------
    ProtocolError
        ``short``, ``crc``, ``unknown_type`` or ``bad_length``.
    """
    if len(body) < MIN_BODY:
        raise ProtocolError("short", f"body of {len(body)} bytes (at least {MIN_BODY})", body)
    if crc16(body) != 0:  # the CRC of a valid body, CRC bytes included, is 0
        raise ProtocolError("crc", "CRC mismatch", body)
    type_, seq, payload = body[0], body[1], bytes(body[2:-2])
    if check_type:
        if type_ not in TYPE_NAMES:
            raise ProtocolError("unknown_type", f"unknown message type 0x{type_:02x}", body)
        if not payload_ok(type_, payload):
            raise ProtocolError("bad_length", f"{TYPE_NAMES[type_]} with a payload of "
                                f"{len(payload)} bytes", body)
    return Frame(type_, seq, payload)


def decode_frame(encoded: bytes, *, check_type: bool = True) -> Frame:
    """Decode one frame given without its ``0x00`` delimiter.

    Raises
    ------
    ProtocolError
        For every reason the protocol drops a frame (see :data:`ERROR_KINDS`).
    """
    if len(encoded) > MAX_ENCODED:
        raise ProtocolError("too_long", f"{len(encoded)} bytes before the delimiter "
                            f"(at most {MAX_ENCODED})", encoded[:64])
    if b"\x00" in encoded:
        raise ProtocolError("cobs", "zero byte inside a frame", encoded)
    try:
        body = _cobs.decode(encoded)
    except _cobs.DecodeError as exc:
        raise ProtocolError("cobs", f"invalid COBS ({exc})", encoded) from None
    return decode_body(body, check_type=check_type)


class FrameDecoder:
    """Cut a byte stream into checked frames, resynchronising at every ``0x00``.

    Parameters
    ----------
    on_error : callable or None
        Called with each :class:`ProtocolError` (a dropped frame).
    check_type : bool
        Reject unknown types and wrong payload lengths (the host does; a
        device model that answers them with ``ERROR`` passes False and checks
        itself).

    Notes
    -----
    Empty frames (two zeros in a row) are ignored and not counted.  After more
    than :data:`MAX_ENCODED` bytes without a zero the frame is dropped as
    ``too_long`` once, and bytes are discarded up to and including the next
    zero.  ``errors`` counts drops by kind.
    """

    def __init__(self, on_error: Callable[[ProtocolError], None] | None = None,
                 check_type: bool = True):
        self._buf = bytearray()
        self._overflow = False
        self._on_error = on_error
        self._check_type = check_type
        self.errors: Counter[str] = Counter()
        self.frames = 0

    @property
    def n_errors(self) -> int:
        """Frames dropped so far."""
        return sum(self.errors.values())

    @property
    def pending(self) -> int:
        """Bytes held of a frame not yet delimited."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget any partial frame (the counters stay)."""
        self._buf.clear()
        self._overflow = False

    def _drop(self, err: ProtocolError) -> None:
        self.errors[err.kind] += 1
        if self._on_error is not None:
            self._on_error(err)

    def feed(self, data: bytes | bytearray | memoryview | Iterable[int]) -> list[Frame]:
        """Add bytes; return the valid frames they complete, in order."""
        out: list[Frame] = []
        buf = self._buf
        data = bytes(data)
        start = 0
        while True:
            z = data.find(0, start)
            chunk = data[start:] if z < 0 else data[start:z]
            if not self._overflow:
                buf += chunk
                if len(buf) > MAX_ENCODED:
                    self._drop(ProtocolError("too_long", f"more than {MAX_ENCODED} bytes "
                                             "without a delimiter", bytes(buf[:64])))
                    self._overflow = True
                    buf.clear()
            if z < 0:
                return out
            start = z + 1
            if self._overflow:
                self._overflow = False
                continue
            if buf:
                try:
                    out.append(decode_frame(bytes(buf), check_type=self._check_type))
                    self.frames += 1
                except ProtocolError as err:
                    self._drop(err)
                buf.clear()


# ---------------------------------------------------------------- message payloads
_S16 = struct.Struct("<hh")
_CONFIG = struct.Struct("<hhBB")


def _i16(v: int, name: str) -> int:
    v = int(v)
    if not -32768 <= v <= 32767:
        raise ValueError(f"{name} must fit an i16, got {v}")
    return v


def hello_req(seq: int, protocol: int = PROTOCOL_VERSION) -> bytes:
    """``HELLO_REQ`` frame."""
    return encode_frame(HELLO_REQ, seq, bytes((protocol,)))


def motor(seq: int, left_us: int, right_us: int) -> bytes:
    """``MOTOR`` frame: wheel offsets from the stop pulse in us, positive = forward."""
    return encode_frame(MOTOR, seq, _S16.pack(_i16(left_us, "left_us"), _i16(right_us, "right_us")))


def stop(seq: int) -> bytes:
    """``STOP`` frame."""
    return encode_frame(STOP, seq)


def config(seq: int, trim_left_us: int, trim_right_us: int, n_sensors: int, average: int) -> bytes:
    """``CONFIG`` frame (the device checks the ranges and answers ``ERROR BAD_VALUE``)."""
    return encode_frame(CONFIG, seq, _CONFIG.pack(_i16(trim_left_us, "trim_left_us"),
                                                  _i16(trim_right_us, "trim_right_us"),
                                                  int(n_sensors) & 0xFF, int(average) & 0xFF))


def hello(seq: int, protocol: int, fw: tuple[int, int, int], n_sensors: int,
          report_period_ms: int) -> bytes:
    """``HELLO`` frame (device side)."""
    return encode_frame(HELLO, seq, bytes((protocol, *fw, n_sensors, report_period_ms)))


def sensors(seq: int, ack: int, status: int, rx_errors: int, values: Iterable[int]) -> bytes:
    """``SENSORS`` frame (device side)."""
    vals = [int(v) for v in values]
    if len(vals) > MAX_SENSORS:
        raise ValueError(f"at most {MAX_SENSORS} sensor values, got {len(vals)}")
    payload = struct.pack(f"<BBHB{len(vals)}H", ack, status, min(int(rx_errors), 65535),
                          len(vals), *vals)
    return encode_frame(SENSORS, seq, payload)


def error(seq: int, code: int, detail: int) -> bytes:
    """``ERROR`` frame (device side)."""
    return encode_frame(ERROR, seq, bytes((code, detail & 0xFF)))


@dataclass(frozen=True)
class Hello:
    seq: int
    protocol: int
    firmware: tuple[int, int, int]
    n_sensors: int
    report_period_ms: int


@dataclass(frozen=True)
class Sensors:
    seq: int
    ack: int
    status: int
    rx_errors: int
    values: tuple[int, ...]


@dataclass(frozen=True)
class DeviceError:
    seq: int
    code: int
    detail: int


def parse_device_message(frame: Frame) -> Hello | Sensors | DeviceError:
    """Turn a checked device frame into a message object."""
    p = frame.payload
    if frame.type == HELLO:
        return Hello(frame.seq, p[0], (p[1], p[2], p[3]), p[4], p[5])
    if frame.type == SENSORS:
        n = p[4]
        return Sensors(frame.seq, p[0], p[1], p[2] | (p[3] << 8),
                       struct.unpack_from(f"<{n}H", p, 5))
    if frame.type == ERROR:
        return DeviceError(frame.seq, p[0], p[1])
    raise ValueError(f"frame type {frame.name} is not a device message")

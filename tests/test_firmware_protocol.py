"""The firmware's C protocol code, built for the host: vectors, device logic, fuzz, and agreement
with an independent Python codec (and with ``rtcldl.robot.protocol`` when it is installed)."""
from __future__ import annotations

import ctypes
import re
import subprocess

import numpy as np
import pytest
from fwtools import BUILD, VECTORS, body, cobs_decode, cobs_encode, make


def _vectors():
    out = []
    for line in VECTORS.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            b, f = line.split()
            out.append((bytes.fromhex(b), bytes.fromhex(f)))
    return out


class _Rx(ctypes.Structure):
    _fields_ = [("buf", ctypes.c_uint8 * 61), ("len", ctypes.c_uint8), ("overflow", ctypes.c_uint8),
                ("body", ctypes.c_uint8 * 61), ("body_len", ctypes.c_uint8)]


RX_FRAME = 1


@pytest.fixture(scope="module")
def lib():
    make("host")
    so = ctypes.CDLL(str(BUILD / "libfwproto.so"))
    so.proto_crc16.restype = ctypes.c_uint16
    so.proto_crc16.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    so.proto_build_frame.restype = ctypes.c_size_t
    so.proto_build_frame.argtypes = [ctypes.c_uint8, ctypes.c_uint8, ctypes.c_char_p, ctypes.c_size_t,
                                     ctypes.c_char_p]
    so.proto_rx_feed.restype = ctypes.c_int
    so.proto_rx_feed.argtypes = [ctypes.POINTER(_Rx), ctypes.c_uint8]
    so.proto_rx_init.argtypes = [ctypes.POINTER(_Rx)]
    return so


def c_frame(lib, b: bytes) -> bytes:
    out = ctypes.create_string_buffer(64)
    n = lib.proto_build_frame(b[0], b[1], b[2:-2], len(b) - 4, out)
    return out.raw[:n]


def c_receive(lib, stream: bytes) -> list[bytes]:
    rx = _Rx()
    lib.proto_rx_init(ctypes.byref(rx))
    got = []
    for byte in stream:
        if lib.proto_rx_feed(ctypes.byref(rx), byte) == RX_FRAME:
            got.append(bytes(rx.body[:rx.body_len]))
    return got


def test_c_host_tests_pass():
    make("host")
    proc = subprocess.run([str(BUILD / "test_protocol"), str(VECTORS)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    m = re.search(r"vectors: (\d+) checked", proc.stdout)
    assert m and int(m.group(1)) == len(_vectors())
    assert re.search(r"\d+ checks, 0 failures", proc.stdout)


def test_c_fuzz_no_crash_no_false_accept():
    make("host")
    proc = subprocess.run([str(BUILD / "fuzz_protocol"), "150000", "1"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
    m = re.search(r"(\d+) bad inputs \((\d+) body-level, (\d+) wire-level, (\d+) garbage\), (\d+) intact", proc.stdout)
    assert m, proc.stdout
    bad, body_level, wire, garbage, intact = map(int, m.groups())
    assert bad >= 100_000 and min(body_level, wire, garbage) > 30_000 and intact > 30_000
    assert "false accepts 0 body-level, 0 other; intact frames lost 0" in proc.stdout
    assert "bad inputs the device did not count 0" in proc.stdout


def test_vectors_c_and_python_codec(lib):
    for b, f in _vectors():
        assert c_frame(lib, b) == f
        assert cobs_encode(b) + b"\x00" == f
        assert cobs_decode(f[:-1]) == b
        assert c_receive(lib, f) == [b]
        assert lib.proto_crc16(b, len(b)) == 0


def test_random_bodies_agree(lib):
    rng = np.random.default_rng(20261215)
    for _ in range(2000):
        n = int(rng.integers(0, 57))
        payload = bytes(rng.choice([0, 0, 1, 255, 17], size=n).astype(np.uint8)) if rng.random() < 0.5 \
            else bytes(rng.integers(0, 256, size=n, dtype=np.uint8))
        b = body(int(rng.integers(0, 256)), int(rng.integers(0, 256)), payload)
        f = c_frame(lib, b)
        assert f == cobs_encode(b) + b"\x00"
        assert c_receive(lib, b"\x13\x00" + f) == [b]


def test_random_streams_accept_the_same_frames(lib):
    """C receiver vs the Python decoder on streams of good frames, garbage and corrupted frames."""
    import binascii
    rng = np.random.default_rng(7)
    good = [body(2, i, bytes(rng.integers(0, 256, size=4, dtype=np.uint8))) for i in range(300)]
    stream = bytearray()
    for b in good:
        kind = rng.integers(0, 3)
        if kind == 0:
            stream += bytes(rng.integers(0, 256, size=int(rng.integers(1, 80)), dtype=np.uint8))
        elif kind == 1:
            f = bytearray(cobs_encode(b))
            f[int(rng.integers(0, len(f)))] ^= 1 << int(rng.integers(0, 8))
            stream += f
        stream += b"\x00" + cobs_encode(b) + b"\x00"
    stream = bytes(stream)

    def py_receive(s: bytes) -> list[bytes]:
        out = []
        for raw in s.split(b"\x00")[:-1]:
            if not raw or len(raw) > 61:
                continue
            d = cobs_decode(raw)
            if d is not None and len(d) >= 4 and binascii.crc_hqx(d, 0) == 0:
                out.append(d)
        return out

    c_got, py_got = c_receive(lib, stream), py_receive(stream)
    assert c_got == py_got
    assert [g for g in c_got if g[0] == 2] == good


def _mixed_stream(seed: int) -> tuple[bytes, list[bytes]]:
    """Good frames of every length, garbage, corrupted and overlong frames, empty frames; and the
    bodies (without CRC) of the good frames that follow a delimiter (after garbage that does not
    end in one, the good frame is lost with it: that is the framing, not an error)."""
    rng = np.random.default_rng(seed)
    out = bytearray()
    expected = []
    for i in range(400):
        b = body(int(rng.integers(0, 256)), i & 0xFF, bytes(rng.integers(0, 256, size=int(rng.integers(0, 57)),
                                                                       dtype=np.uint8)))
        kind = int(rng.integers(0, 5))
        if kind == 0:
            out += bytes(rng.integers(0, 256, size=int(rng.integers(1, 90)), dtype=np.uint8))
        elif kind == 1:
            f = bytearray(cobs_encode(b))
            f[int(rng.integers(0, len(f)))] ^= 1 << int(rng.integers(0, 8))
            out += f + b"\x00"
        elif kind == 2:
            out += b"\x07" * int(rng.integers(62, 200)) + b"\x00"
        elif kind == 3:
            out += b"\x00\x00"
        if not out or out[-1] == 0:
            expected.append(b[:-2])
        out += cobs_encode(b) + b"\x00"
    return bytes(out), expected


def test_against_robot_protocol(lib):
    """The host library's codec (rtcldl.robot.protocol) and the C code: same frames, same drops."""
    protocol = pytest.importorskip("rtcldl.robot.protocol")
    for b, f in _vectors():
        assert protocol.encode_frame(b[0], b[1], b[2:-2]) == f == c_frame(lib, b)
        fr = protocol.decode_frame(f[:-1])
        assert (fr.type, fr.seq, fr.payload) == (b[0], b[1], b[2:-2])
    for seed in range(3):
        stream, expected = _mixed_stream(seed)
        dec = protocol.FrameDecoder(check_type=False)
        py = [bytes([fr.type, fr.seq]) + fr.payload for fr in dec.feed(stream)]
        rx = _Rx()
        lib.proto_rx_init(ctypes.byref(rx))
        c, c_errors = [], 0
        for byte in stream:
            r = lib.proto_rx_feed(ctypes.byref(rx), byte)
            if r == RX_FRAME:
                c.append(bytes(rx.body[:rx.body_len - 2]))
            elif r != 0:
                c_errors += 1
        assert c == py
        assert [g for g in c if g in expected] == expected and len(expected) > 300
        assert c_errors == dec.n_errors > 0

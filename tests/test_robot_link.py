"""The host link against the simulated Arduino over a real pty: handshake, safety, every link fault."""
from __future__ import annotations

import time

import pytest

pytest.importorskip("serial")
pytest.importorskip("cv2")

from rtcldl.robot import protocol as P  # noqa: E402
from rtcldl.robot.config import RobotConfig  # noqa: E402
from rtcldl.robot.link import ConnectError, SerialLink, VersionMismatch, open_serial  # noqa: E402
from rtcldl.robot.simdevice import STOP_PULSE_US, SimPlant, SimulatedArduino  # noqa: E402
from rtcldl.robot.simfaults import FaultEvent, FaultPlan  # noqa: E402
from rtcldl.sim import SimConfig, Track, World  # noqa: E402

CFG = RobotConfig()
# Tests of everything but link loss allow 3 s of silence: on a loaded machine the device
# thread can starve for longer than the protocol's 300 ms, which would add a reconnect.
QUIET = CFG.replace(link_timeout_s=3.0)
WAIT = 10.0  # generous bound on waiting for real I/O on a loaded machine (never asserted)


@pytest.fixture(scope="module")
def raster():
    return Track.straight(400.0).rasterise(SimConfig())


def make_plant(raster):
    world = World(SimConfig(dt=CFG.dt), track=Track.straight(400.0), raster=raster)
    return SimPlant(world, CFG)


def until(cond, link=None, timeout=WAIT):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if link is not None:
            link.service()
        if cond():
            return True
        time.sleep(0.002)
    return False


def test_handshake_motor_ack_and_lockstep_advance(raster):
    plant = make_plant(raster)
    with SimulatedArduino(plant, lockstep=True) as dev:
        link = SerialLink(dev.port, QUIET)
        hello = link.connect(timeout=WAIT)
        assert (hello.protocol, hello.firmware, hello.n_sensors) == (1, (1, 0, 0), 8)
        assert until(lambda: link.sensors is not None, link)  # the answer to the STOP on link
        assert link.sensors.status & P.ST_LINKED and link.sensors.status & P.ST_HOST_STOP
        x0 = plant.pose[0]
        for k in range(5):
            seq = link.send_motor(105, 105)
            s = link.wait_ack(seq)
            assert s.ack == seq and s.status & P.ST_DRIVING
        assert plant.steps == 5  # one world step per MOTOR
        assert plant.pulses == (1605, 1395)  # right servo mirrored
        assert plant.pose[0] - x0 == pytest.approx(5 * 10.0 * CFG.dt, rel=1e-6)
        assert link.link_errors == 0
        link.close()
        assert until(lambda: plant.pulses == (STOP_PULSE_US, STOP_PULSE_US))  # STOP on exit


def test_device_refuses_commands_before_hello_and_checks_config(raster):
    plant = make_plant(raster)
    with SimulatedArduino(plant) as dev:
        ser = open_serial(dev.port)
        dec = P.FrameDecoder()
        got = []

        def read_until(n):
            return until(lambda: (got.extend(P.parse_device_message(f) for f in
                                             dec.feed(ser.read(ser.in_waiting or 1))), len(got) >= n)[1])

        ser.write(b"\x00" + P.motor(0, 100, 100))
        assert read_until(1)
        assert got[-1] == P.DeviceError(got[-1].seq, P.ERR_NOT_LINKED, P.MOTOR)
        assert plant.pulses == (STOP_PULSE_US, STOP_PULSE_US)
        ser.write(P.hello_req(1))
        assert read_until(2) and isinstance(got[-1], P.Hello)
        ser.write(P.config(2, 5, -3, 9, 4))  # 9 sensors: field 2 out of range
        assert read_until(3) and got[-1].code == P.ERR_BAD_VALUE and got[-1].detail == 2
        ser.write(P.encode_frame(0x42, 3, b""))
        assert read_until(4) and got[-1].code == P.ERR_UNKNOWN_TYPE and got[-1].detail == 0x42
        ser.write(P.encode_frame(P.MOTOR, 4, b"\x01"))
        assert read_until(5) and got[-1].code == P.ERR_BAD_LENGTH
        ser.write(P.config(5, 5, -3, 4, 2))
        assert read_until(6) and isinstance(got[-1], P.Sensors) and len(got[-1].values) == 4
        ser.write(P.motor(6, 100, 100))
        assert read_until(7) and got[-1].ack == 6 and got[-1].rx_errors == 2
        assert plant.pulses == (1605, 1397)  # trims applied
        ser.close()


def test_command_timeout_stops_the_motors_and_sets_the_flag(raster):
    t = [0.0]
    plant = make_plant(raster)
    with SimulatedArduino(plant, lockstep=True, clock=lambda: t[0]) as dev:
        link = SerialLink(dev.port, QUIET)
        link.connect(timeout=WAIT)
        seq = link.send_motor(100, 100)
        assert link.wait_ack(seq).status & P.ST_DRIVING
        t[0] += 0.25  # no MOTOR for 250 ms of the device's clock
        assert until(lambda: plant.pulses == (STOP_PULSE_US, STOP_PULSE_US))
        t[0] += 0.2  # next heartbeat carries the flag
        assert until(lambda: link.sensors.status & P.ST_TIMEOUT, link)
        seq = link.send_motor(100, 100)
        s = link.wait_ack(seq)
        assert not s.status & P.ST_TIMEOUT and s.status & P.ST_DRIVING
        link.close()


def test_wrong_protocol_version_is_refused_naming_both(raster):
    with SimulatedArduino(make_plant(raster), protocol=2) as dev:
        link = SerialLink(dev.port, CFG)
        with pytest.raises(VersionMismatch, match="host speaks version 1.*version 2") as ei:
            link.connect(timeout=WAIT)
        assert (ei.value.host, ei.value.device) == (1, 2)
        link.close()


def test_no_device_gives_a_clear_connect_error(tmp_path):
    link = SerialLink(str(tmp_path / "ttyNONE"), CFG.replace(connect_timeout_s=0.3))
    with pytest.raises(ConnectError, match="no HELLO"):
        link.connect(timeout=0.3)


@pytest.mark.parametrize("kind,param", [("garbage", 40.0), ("corrupt", 0.0), ("truncate", 3.0)])
def test_garbled_frames_are_dropped_counted_and_the_link_carries_on(raster, kind, param):
    plant = make_plant(raster)
    plan = FaultPlan([FaultEvent(3, kind, param)], seed=1)
    with SimulatedArduino(plant, faults=plan) as dev:
        link = SerialLink(dev.port, QUIET)
        link.connect(timeout=WAIT)
        acks = []
        for _ in range(8):
            seq = link.send_motor(50, 50)
            s = link.wait_ack(seq)  # a lost answer is recovered by the heartbeat's ack
            acks.append(s is not None and s.ack == seq)
        assert all(acks)
        assert dev.injected[kind] == 1
        assert link.link_errors >= 1 and set(link.errors) <= set(P.ERROR_KINDS)
        assert link.reconnects == 0 and link.linked
        link.close()


@pytest.mark.parametrize("kind,param,cause", [("drop", 0.5, "silence"), ("unplug", 0.4, "port_gone"),
                                              ("stall", 0.4, "device_reset"),
                                              ("drop", 0.15, "no_ack")])
def test_link_loss_stops_commanding_and_reconnects_with_backoff(raster, kind, param, cause):
    plant = make_plant(raster)
    plan = FaultPlan([FaultEvent(2, kind, param)])
    with SimulatedArduino(plant, faults=plan) as dev:
        link = SerialLink(dev.port, CFG)
        link.connect(timeout=WAIT)
        for _ in range(2):
            link.wait_ack(link.send_motor(50, 50))
        seq = link.send_motor(50, 50)  # the fault swallows this one
        assert link.wait_ack(seq) is None and not link.linked
        assert link.send_motor(50, 50) is None  # nothing is sent while the link is down
        # unplugged or reset: no pulses at once; a drop: the device's command timeout
        assert until(lambda: plant.pulses == (STOP_PULSE_US, STOP_PULSE_US))
        assert until(lambda: link.linked and link.sensors is not None, link)
        assert link.reconnects >= 1  # (a starved device thread may add one)
        lost = dict(link.losses)
        # a drop shorter than the silence timeout: reports resume, but the command was lost
        assert lost.get(cause, 0) >= 1 or (kind in ("stall", "drop") and lost.get("silence", 0) >= 1), lost
        s = link.wait_ack(link.send_motor(50, 50))
        assert s is not None and s.status & P.ST_DRIVING
        if kind == "stall":
            assert link.status_seen & P.ST_WDT_RESET or lost.get("silence")
        link.close()


def test_drop_lets_the_device_timeout_stop_the_motors(raster):
    plant = make_plant(raster)
    with SimulatedArduino(plant, lockstep=False) as dev:
        link = SerialLink(dev.port, CFG)
        link.connect(timeout=WAIT)
        link.send_motor(100, 100)
        assert until(lambda: plant.pulses == (1600, 1400))
        dev.inject("drop", param=1.0)
        assert until(lambda: plant.pulses == (STOP_PULSE_US, STOP_PULSE_US))  # its watchdog
        link.close()

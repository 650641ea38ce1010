"""Faults the simulated Arduino can inject, on a schedule or on demand.

A :class:`FaultPlan` holds events ``(at, kind, param)``: the fault ``kind``
fires when the device is about to handle its ``at``-th ``MOTOR`` command
(0-based; deterministic in lockstep).  ``SimulatedArduino.inject(kind, ...)``
fires one at once.  Kinds (``param`` in brackets):

========== ==================================================================
``drop``     the link goes silent both ways for ``param`` s (bytes vanish);
             the device's own command timeout stops the motors
``unplug``   the port disappears for ``param`` s (pty closed, port link
             removed), then comes back as a freshly powered device
``stall``    the firmware hangs for ``param`` s; beyond 250 ms the watchdog
             resets it (``WDT_RESET`` set, link down, boot ``HELLO``)
``garbage``  ``param`` random non-zero bytes are sent before the next frame
             (the frame they run into is lost as well)
``corrupt``  one bit of the next outgoing frame is flipped (a CRC error)
``truncate`` the next outgoing frame loses ``param`` bytes of its tail before
             the delimiter
``version``  not an event: give ``SimulatedArduino(protocol=...)`` instead
========== ==================================================================

Camera dropouts are not a device fault; :meth:`FaultPlan.random` also draws a
schedule of them for the synthetic camera (``camera_dropouts``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["FaultPlan", "FaultEvent", "DEVICE_FAULTS"]

DEVICE_FAULTS = ("drop", "unplug", "stall", "garbage", "corrupt", "truncate")
WATCHDOG_S = 0.25  # the firmware's AVR watchdog (PROTOCOL.md, "Safety")


@dataclass(frozen=True)
class FaultEvent:
    at: int
    kind: str
    param: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in DEVICE_FAULTS:
            raise ValueError(f"kind must be one of {DEVICE_FAULTS}, got {self.kind!r}")


@dataclass
class FaultPlan:
    """Scheduled device faults plus a camera-dropout schedule.

    Parameters
    ----------
    events : list of FaultEvent
        Device faults by ``MOTOR`` index.
    camera_dropouts : list of (tick, n_ticks)
        The synthetic camera delivers no frame for ``n_ticks`` from ``tick``.
    seed : int
        Seed of the bytes the faults make up (garbage, bit positions).
    """

    events: list[FaultEvent]
    camera_dropouts: list[tuple[int, int]] = field(default_factory=list)
    seed: int = 0

    def __post_init__(self) -> None:
        self._by_motor: dict[int, list[FaultEvent]] = {}
        for ev in self.events:
            self._by_motor.setdefault(ev.at, []).append(ev)
        self._rng = np.random.default_rng(self.seed)
        self._out: list[tuple[str, float]] = []

    @classmethod
    def random(cls, steps: int, seed: int = 0, per_1000: float = 2.0,
               camera_per_1000: float = 2.0, camera_max_ticks: int = 10) -> "FaultPlan":
        """A seeded random plan: about ``per_1000`` device faults per 1000 ``MOTOR``s (all kinds
        equally likely) and ``camera_per_1000`` camera dropouts of 1..``camera_max_ticks`` ticks."""
        rng = np.random.default_rng(seed)
        n = rng.poisson(per_1000 * steps / 1000.0)
        at = np.sort(rng.choice(np.arange(50, max(steps, 51)), size=min(n, max(steps - 50, 0)),
                                replace=False)) if steps > 50 else np.array([], dtype=int)
        events = []
        for a in at:
            kind = DEVICE_FAULTS[int(rng.integers(len(DEVICE_FAULTS)))]
            param = {"drop": rng.uniform(0.35, 0.8), "unplug": rng.uniform(0.2, 0.8),
                     "stall": rng.uniform(0.3, 0.5), "garbage": float(rng.integers(1, 80)),
                     "corrupt": 0.0, "truncate": float(rng.integers(1, 6))}[kind]
            events.append(FaultEvent(int(a), kind, float(param)))
        m = rng.poisson(camera_per_1000 * steps / 1000.0)
        ticks = np.sort(rng.choice(np.arange(20, max(steps, 21)), size=min(m, max(steps - 20, 0)),
                                   replace=False)) if steps > 20 else np.array([], dtype=int)
        cams = [(int(t), int(rng.integers(1, camera_max_ticks + 1))) for t in ticks]
        return cls(events, cams, seed=seed + 7)

    def counts(self) -> dict[str, int]:
        """Scheduled events by kind (camera dropouts as ``camera``)."""
        out = {k: 0 for k in DEVICE_FAULTS}
        for ev in self.events:
            out[ev.kind] += 1
        out["camera"] = len(self.camera_dropouts)
        return out

    # ------------------------------------------------------------ device hooks
    def before_motor(self, dev: Any, frame: Any) -> bool:
        """Fire the events due at this MOTOR; True if the frame is lost to them."""
        evs = self._by_motor.pop(dev.motors, None)
        if not evs:
            return False
        lost = False
        for ev in evs:
            lost |= self.apply(dev, ev.kind, {"param": ev.param})
        if lost:
            dev.motors += 1  # the lost command still counts, so the schedule moves on
        return lost

    def apply(self, dev: Any, kind: str, params: dict) -> bool:
        """Do one fault to ``dev``; True if it swallows the frame being handled."""
        p = float(params.get("param", 0.0))
        dev.injected[kind] += 1
        now = dev.clock()
        if kind == "drop":
            dev._mute_until = now + p
            return True
        if kind == "unplug":
            dev.plant.set_pulses(1500, 1500)  # no power, no pulses: the servos stop
            dev._unplug_until = now + p
            dev._unplug()
            return True
        if kind == "stall":
            time.sleep(p)  # the firmware's loop is stuck (the device thread, not the host)
            if p > WATCHDOG_S:
                dev._decoder.reset()
                dev._power_up(wdt=True)
                return True
            return False
        if kind in ("garbage", "corrupt", "truncate"):
            self._out.append((kind, p))
            return False
        raise ValueError(f"unknown fault kind {kind!r}")

    def outgoing(self, dev: Any, frame: bytes) -> bytes:
        """Apply pending output faults to a frame about to be written."""
        if not self._out:
            return frame
        out = bytearray(frame)
        for kind, p in self._out:
            if kind == "garbage":
                junk = self._rng.integers(1, 256, size=max(int(p), 1)).astype(np.uint8).tobytes()
                out[0:0] = junk
            elif kind == "corrupt":
                i = len(out) - len(frame) + int(self._rng.integers(0, len(frame) - 1))
                bit = 1 << int(self._rng.integers(0, 8))
                if out[i] ^ bit == 0:  # never make a zero: that would split the frame
                    bit = (bit << 1) & 0xFF or 1
                out[i] ^= bit
            else:  # truncate: lose the last bytes before the delimiter
                k = min(max(int(p), 1), len(out) - 2)
                del out[len(out) - 1 - k:len(out) - 1]
        self._out.clear()
        return bytes(out)

"""The robot's body in a pymunk ``Space``: two drive engines.

``kinematic`` (default)
    A pymunk KINEMATIC body.  Each step it gets the velocity of the exact
    unicycle chord, ``(p(t+dt) - p(t)) / dt`` for the arc that constant wheel
    speeds trace, and the turn rate ``omega = (V_R - V_L) / wheel_base``;
    pymunk's integrator (``p += v dt``, ``angle += omega dt``) then lands the
    body exactly on the arc.
``dynamic``
    A pymunk DYNAMIC body with mass and moment of inertia, driven by one
    traction force per wheel, applied at the wheel's contact point: along the
    wheel, ``m/2 * traction * (V_wheel - v_contact)`` capped at
    ``m/2 * long_friction``; across it, a force that cancels the contact's
    sideways velocity within a sub-step, capped at ``m/2 * lateral_friction``
    (so the robot slides when a turn asks for more grip).  ``substeps`` pymunk
    steps per simulation step keep the explicit traction law stable.
    Units: mass in kg, length in cm, so forces are kg cm / s^2.

Speed: a tick must cost a few microseconds, and each pymunk property access
costs about 0.3-0.9 us of Python wrapping.  The kinematic drive therefore
calls the same Chipmunk functions that pymunk's ``Body.velocity`` setter,
``Body.angle`` getter and ``Space.step`` call, through pymunk's own cffi
``lib`` (``fast=True``, the default when available).  The result is bit for
bit that of the public API (tested); ``fast=False`` uses the public API.
"""
from __future__ import annotations

import math

import pymunk

try:  # pymunk's own cffi binding: the public properties wrap exactly these calls
    from pymunk._chipmunk_cffi import lib as _cp
except ImportError:  # pragma: no cover - other pymunk builds: public API only
    _cp = None

from rtcldl.sim.config import SimConfig

__all__ = ["KinematicDrive", "DynamicDrive", "make_drive", "ENGINES"]

ENGINES = ("kinematic", "dynamic")


class _Drive:
    def __init__(self, config: SimConfig, body_type: int, fast: bool = True) -> None:
        self.config = config
        self.space = pymunk.Space()
        if body_type == pymunk.Body.DYNAMIC:
            r = config.wheel_base / 2.0
            moment = config.inertia_scale * config.mass * r * r
            self.body = pymunk.Body(config.mass, moment, body_type=body_type)
        else:
            self.body = pymunk.Body(body_type=body_type)
        # A shape makes the body a regular member of the space (and of pymunk's
        # debug drawing); the world has nothing to collide with.
        shape = pymunk.Circle(self.body, config.wheel_base / 2.0)
        shape.mass = config.mass if body_type == pymunk.Body.DYNAMIC else 0.0
        shape.sensor = True
        self.space.add(self.body, shape)
        self._dt = config.dt
        self._half_b = config.wheel_base / 2.0
        self._inv_b = 1.0 / config.wheel_base
        self.fast = bool(fast and _cp is not None)
        self._cb = self.body._body if self.fast else None
        self._cs = self.space._space if self.fast else None

    def place(self, x: float, y: float, heading: float) -> None:
        """Put the body at a pose, at rest."""
        self.body.position = (float(x), float(y))
        self.body.angle = float(heading)
        self.body.velocity = (0.0, 0.0)
        self.body.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(self.body)

    def pose(self) -> tuple[float, float, float]:
        """``(x, y, heading)``."""
        if self.fast:
            p = _cp.cpBodyGetPosition(self._cb)
            return p.x, p.y, _cp.cpBodyGetAngle(self._cb)
        p = self.body.position
        return p[0], p[1], self.body.angle


class KinematicDrive(_Drive):
    """Exact unicycle motion through a pymunk kinematic body (see module docstring)."""

    def __init__(self, config: SimConfig, fast: bool = True) -> None:
        super().__init__(config, pymunk.Body.KINEMATIC, fast)

    def drive(self, v_left: float, v_right: float) -> tuple[float, float, float]:
        """Advance the space by ``dt`` with constant wheel speeds (cm/s); returns the new pose."""
        dt = self._dt
        v = 0.5 * (v_left + v_right)
        omega = (v_right - v_left) * self._inv_b
        fast = self.fast
        theta = _cp.cpBodyGetAngle(self._cb) if fast else self.body.angle
        wdt = omega * dt
        if abs(wdt) < 1e-9:  # straight: the arc's chord along the mid heading
            mid = theta + 0.5 * wdt
            vx, vy = v * math.cos(mid), v * math.sin(mid)
        else:
            r = v / omega / dt
            vx = r * (math.sin(theta + wdt) - math.sin(theta))
            vy = r * (math.cos(theta) - math.cos(theta + wdt))
        if fast:
            cb = self._cb
            _cp.cpBodySetVelocity(cb, (vx, vy))
            _cp.cpBodySetAngularVelocity(cb, omega)
            _cp.cpSpaceStep(self._cs, dt)
            p = _cp.cpBodyGetPosition(cb)
            return p.x, p.y, _cp.cpBodyGetAngle(cb)
        body = self.body
        body.velocity = (vx, vy)
        body.angular_velocity = omega
        self.space.step(dt)
        p = body.position
        return p[0], p[1], body.angle


class DynamicDrive(_Drive):
    """Mass, inertia and wheel traction with limited friction (see module docstring)."""

    def __init__(self, config: SimConfig, fast: bool = True) -> None:
        # the dynamic drive always uses the public API (it is not the default engine)
        super().__init__(config, pymunk.Body.DYNAMIC, fast=False)
        self._h = config.dt / config.substeps
        half_m = 0.5 * config.mass
        self._k_long = half_m * config.traction
        self._cap_long = half_m * config.long_friction
        # cancel the sideways velocity within one sub-step, at most half per sub-step
        # (two coupled wheels: the full impulse would overshoot through the rotation)
        self._k_lat = half_m * 0.5 / self._h
        self._cap_lat = half_m * config.lateral_friction

    def drive(self, v_left: float, v_right: float) -> tuple[float, float, float]:
        """Advance the space by ``dt`` in ``substeps`` steps, applying traction each; returns the pose."""
        body = self.body
        hb = self._half_b
        for _ in range(self.config.substeps):
            theta = body.angle
            c, s = math.cos(theta), math.sin(theta)
            vel = body.velocity
            w = body.angular_velocity
            # body-frame velocity of the centre: forward u, left q
            u = vel[0] * c + vel[1] * s
            q = -vel[0] * s + vel[1] * c
            for side, v_cmd in ((1.0, v_left), (-1.0, v_right)):
                # contact at (0, side*hb): velocity = v + w x r -> (u - w*side*hb, q)
                v_long = u - w * side * hb
                f_long = self._k_long * (v_cmd - v_long)
                if f_long > self._cap_long:
                    f_long = self._cap_long
                elif f_long < -self._cap_long:
                    f_long = -self._cap_long
                f_lat = -self._k_lat * q
                if f_lat > self._cap_lat:
                    f_lat = self._cap_lat
                elif f_lat < -self._cap_lat:
                    f_lat = -self._cap_lat
                body.apply_force_at_local_point((f_long, f_lat), (0.0, side * hb))
            self.space.step(self._h)
        return self.pose()


def make_drive(config: SimConfig, engine: str = "kinematic", fast: bool = True) -> _Drive:
    """The drive for ``engine`` (one of :data:`ENGINES`)."""
    if engine == "kinematic":
        return KinematicDrive(config, fast)
    if engine == "dynamic":
        return DynamicDrive(config)
    raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")

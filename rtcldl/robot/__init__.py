"""The real robot's host side: camera predictors, serial link, real-time loop, safety.

The same loop (:mod:`rtcldl.robot.loop`) runs against the real robot (a
camera and an Arduino Nano behind a serial port) or against the simulated
world (a synthetic camera and a simulated Arduino that speaks the same
protocol over a pty).  Modules:

* :mod:`~rtcldl.robot.config` -- :class:`RobotConfig`: every parameter, units, signs;
* :mod:`~rtcldl.robot.protocol` -- frames and messages of ``firmware/PROTOCOL.md``;
* :mod:`~rtcldl.robot.link` -- the serial link (handshake, commands, link loss, reconnect);
* :mod:`~rtcldl.robot.camera` -- camera sources and the newest-frame thread;
* :mod:`~rtcldl.robot.predictors` -- frame -> 48 predictors; light sensors -> error;
* :mod:`~rtcldl.robot.loop` -- the fixed-rate loop, faults, statistics;
* :mod:`~rtcldl.robot.ticklog` -- the crash-safe per-tick log and replay;
* :mod:`~rtcldl.robot.realtime` -- real-time hygiene (SCHED_FIFO, pinning, gc);
* :mod:`~rtcldl.robot.simdevice` -- the simulated robot body and Arduino model;
* :mod:`~rtcldl.robot.session` -- assemble and run a hardware or simulated session.

Nothing here is imported by ``import rtcldl``; OpenCV and pyserial load on use.
"""

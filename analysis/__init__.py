"""Verification of rtcldl's z-space derivation against simulation.

Run with ``rtcldl analyse [--out DIR] [--json]``. The scripts use only
rtcldl's public API (``rtcldl``, ``rtcldl.zspace``, ``rtcldl.sim``).

* :mod:`analysis.linear_loop` - the linear test loop, tick by tick.
* :mod:`analysis.checks` - checks 1-5 and 8 on the linear loop.
* :mod:`analysis.linefollower` - checks 2 (line follower), 6 and 7.
* :mod:`analysis.report` - the table, JSON and the markdown report.
"""

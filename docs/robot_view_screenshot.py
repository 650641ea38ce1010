"""Regenerate docs/robot_view.png: the live view of ``rtcldl robot --sim`` in headless Chromium.

    python docs/robot_view_screenshot.py [--out docs/robot_view.png] [--wait 20]

Starts the simulated robot at 30 Hz (eta 0.05, which learns in the simulation; see the
README) with ``--view 127.0.0.1:0``, lets it run ``--wait`` seconds so the plots fill,
takes a 1400 x 1100 screenshot of the page with Debian's ``chromium``, and stops the robot
with SIGINT.
"""
from __future__ import annotations

import argparse
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", "--window-size=1400,1100"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/robot_view.png")
    ap.add_argument("--wait", type=float, default=20.0, help="seconds of driving before the shot")
    a = ap.parse_args()
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        print("no chromium: apt-get install -y chromium", file=sys.stderr)
        return 1
    robot = subprocess.Popen([sys.executable, "-m", "rtcldl.cli", "robot", "--sim", "--rate", "30",
                              "--learning-rate", "0.05", "--steps", "1000000", "--no-reference",
                              "--view", "127.0.0.1:0"], stderr=subprocess.PIPE, text=True)
    try:
        m = re.search(r"live view at (\S+)", robot.stderr.readline())
        if not m:
            print("the robot did not start its view", file=sys.stderr)
            return 1
        time.sleep(a.wait)
        with tempfile.TemporaryDirectory() as profile:
            subprocess.run([browser, *FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=3000",
                            f"--screenshot={a.out}", m.group(1) + "?poll=100"], check=True,
                           stderr=subprocess.DEVNULL, timeout=120)
        print(f"wrote {a.out}")
        return 0
    finally:
        robot.send_signal(signal.SIGINT)
        robot.wait(timeout=60)


if __name__ == "__main__":
    sys.exit(main())

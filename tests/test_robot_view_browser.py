"""The live view in a real browser: headless Chromium (Debian's ``chromium``) loads the page of
``rtcldl robot --sim --rate 0 --view 127.0.0.1:PORT``; the DOM shows values that update, and a
screenshot shows the camera image (not a blank box)."""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import urllib.request

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("serial")

BROWSER = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    BROWSER is None, reason="no Chromium installed: `apt-get install -y chromium` "
                            "(.ci/run installs it) to run the live view's browser test")
WINDOW = "1400,1100"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", f"--window-size={WINDOW}"]


def chromium(url, *args, attempts=3):
    """One headless Chromium run on a fresh profile; its stdout.

    Headless Chromium with ``--virtual-time-budget`` occasionally never exits (seen once in a CI
    run on a loaded machine, not reproducible): such a hung browser is killed and the run repeated
    on a new profile, up to ``attempts`` times.  What the page shows is asserted by the callers.
    """
    for attempt in range(attempts):
        with tempfile.TemporaryDirectory(prefix="rtcldl-chromium-") as profile:
            try:
                r = subprocess.run([BROWSER, *FLAGS, f"--user-data-dir={profile}", *args, url],
                                   capture_output=True, text=True, timeout=90)
            except subprocess.TimeoutExpired:
                if attempt == attempts - 1:
                    raise
                continue
        assert r.returncode == 0, r.stderr[-2000:]
        return r.stdout


def _dom_values(dom):
    body = re.search(r"<body([^>]*)>", dom).group(1)
    attrs = dict(re.findall(r'data-(\w+)="([^"]*)"', body))
    tick = re.search(r'<td id="tick">([^<]*)</td>', dom).group(1)
    state = re.search(r'<span id="state"[^>]*>([^<]*)</span>', dom).group(1)
    return attrs, tick, state


@pytest.fixture(scope="module")
def robot():
    """The simulated robot with the view on a free loopback port; its URL."""
    proc = subprocess.Popen([sys.executable, "-m", "rtcldl.cli", "robot", "--sim", "--rate", "0",
                             "--steps", "100000", "--no-reference", "--learning-rate", "0.05",
                             "--view", "127.0.0.1:0"], stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        line = proc.stderr.readline()
        m = re.search(r"live view at (http://127\.0\.0\.1:\d+/)", line)
        assert m, line
        url = m.group(1)
        for _ in range(600):  # until the loop has published (the first run may compile kernels)
            with urllib.request.urlopen(url + "state.json", timeout=10) as r:
                if b'"tick": ' in r.read():
                    break
            assert proc.poll() is None, proc.stderr.read()
            try:
                proc.wait(timeout=0.1)
            except subprocess.TimeoutExpired:
                pass
        yield url
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
        err = proc.stderr.read()
        assert rc == 0 and "Traceback" not in err, err


def _dump(url):
    # --dump-dom and --screenshot capture the page when it has loaded; a virtual-time budget
    # lets the page's timers run first.  That needs the polling client: the event stream and
    # the MJPEG stream never finish loading, so virtual time would not advance (and with
    # --timeout instead, the capture showed a stale first paint in some runs).  Those two
    # streams are tested from Python (test_robot_view*.py).
    return chromium(url + "?poll=100", "--virtual-time-budget=3000", "--dump-dom")


def test_page_values_update(robot):
    first = _dump(robot)
    threading.Event().wait(1.0)  # "a second apart" (the loop runs on regardless)
    second = _dump(robot)
    (a1, t1, s1), (a2, t2, s2) = _dom_values(first), _dom_values(second)
    for attrs, tick, state in ((a1, t1, s1), (a2, t2, s2)):
        assert int(attrs["events"]) >= 2, attrs   # the page took several live updates
        assert int(attrs["frames"]) >= 1, attrs   # and showed at least one camera frame
        assert state == "learning" and tick.isdigit()
    assert int(t2) > int(t1), (t1, t2)
    for key in ("E", "A_P", "tick_ms_p99", "rate_hz"):
        assert re.search(rf'<td id="{key}">-?\d', second), key
    assert second.count("<line") > 10  # the grid over the image


def test_screenshot_shows_the_camera_image(robot, tmp_path):
    x, y, w, h = map(int, _dom_values(_dump(robot))[0]["cam"].split(","))
    shot = tmp_path / "view.png"
    chromium(robot + "?poll=100", "--virtual-time-budget=3000", f"--screenshot={shot}")
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (1100, 1400)
    cam = img[y + 4:y + h - 4, x + 4:x + w - 4].astype(np.int16)
    b, g, r = cam[..., 0], cam[..., 1], cam[..., 2]
    grey = (np.abs(r - g) < 12) & (np.abs(g - b) < 12)  # the camera is grey; the grid is yellow
    assert grey.mean() > 0.7
    lum = g[grey]
    # a blank box would be one flat colour (the #222 background); the track has ground and line
    assert lum.std() > 20 and lum.mean() > 60, (lum.mean(), lum.std())
    assert (lum < 90).mean() > 0.02 and (lum > 150).mean() > 0.3

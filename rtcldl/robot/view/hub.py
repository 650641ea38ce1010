"""The view's own thread: turns the newest snapshot into JSON and a JPEG, once for all clients.

The :class:`ViewHub` polls the observer's :class:`SnapshotSlot` (it never
signals the loop and the loop never signals it), and for each new snapshot
encodes the frame (``cv2.imencode``, which releases the GIL), reads the
loop's health and the weight distance, and appends the new per-tick samples
to its own 30-s history.  Client threads take what they need from the hub
under the hub's lock, which the loop never touches.
"""
from __future__ import annotations

import json
import threading
import time
from typing import Any

import numpy as np

__all__ = ["ViewHub"]

_WD_MAX = 600  # weight-distance samples kept; halved (every other one dropped) when full


def _num(x: Any) -> Any:
    """JSON-safe number: non-finite -> None, numpy scalars -> Python."""
    if x is None:
        return None
    v = float(x)
    return v if np.isfinite(v) else None


class ViewHub:
    """Polls the snapshot slot and keeps the encoded state for the server's clients.

    Parameters
    ----------
    poll_s : float
        How often the slot is looked at.
    jpeg_quality : int
        ``cv2.IMWRITE_JPEG_QUALITY``.
    wd_every_s : float
        Loop time between weight-distance samples (doubles whenever the history fills).
    """

    def __init__(self, poll_s: float = 0.05, jpeg_quality: int = 75, wd_every_s: float = 1.0):
        self.poll_s, self.jpeg_quality = float(poll_s), int(jpeg_quality)
        self.source: Any = None
        self.cond = threading.Condition()
        self.version = 0           # bumped on every new state (clients wait on cond for it)
        self.state_json = b'{"state": "waiting", "reason": "the loop has not started"}'
        self.jpeg: bytes | None = None
        self.jpeg_seq = 0
        self.frames_encoded = 0
        self.frames_dropped = 0    # frames overwritten by the loop before the hub got to them
        self._seen = 0
        self._wd_every = float(wd_every_s)
        self._wd_next = 0.0
        self.wd_t: list[float] = []
        self.wd: list[list[float]] = []
        self.wd_epoch = 0
        self._hist_t = np.zeros(0)
        self._hist_v = np.zeros((0, 3))
        self.hist_n = 0            # samples ever added to the history
        self._series_n = 0         # of the source's series ring, how far the hub has read
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_build = 0.0
        self._last_state: tuple[str, str] | None = None

    # ------------------------------------------------------------------ control
    def attach(self, source: Any) -> None:
        """Watch ``source`` (a LoopObserver or ReplayObserver) from now on."""
        with self.cond:
            self.source = source
            cap = source.series.capacity
            self._hist_t, self._hist_v = np.zeros(cap), np.zeros((cap, 3))
            self.hist_n = self._series_n = self._seen = 0
            self.wd_t, self.wd, self._wd_next = [], [], 0.0
            self.wd_epoch += 1

    def start(self) -> "ViewHub":
        self._thread = threading.Thread(target=self._run, name="ViewHub", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self.cond:
            self.cond.notify_all()

    def _run(self) -> None:
        while not self._stop.wait(self.poll_s):
            try:
                self.poll()
            except Exception as exc:  # noqa: BLE001 - the view must never take the loop down
                with self.cond:
                    self.state_json = json.dumps({"state": "error", "reason":
                                                  f"view: {exc.__class__.__name__}: {exc}"}).encode()
                    self.version += 1
                    self.cond.notify_all()

    # ------------------------------------------------------------------ one poll
    def poll(self, now: float | None = None) -> bool:
        """Take the newest snapshot if there is one; True if the state was rebuilt.

        Without a new snapshot the state is rebuilt when the loop's state changes (a stop)
        and every 0.5 s (health).
        """
        src = self.source
        if src is None:
            return False
        now = time.monotonic() if now is None else now
        snap = src.slot.latest()
        fresh = snap is not None and snap.seq != self._seen
        state, reason = src.state()
        if not fresh and now - self._last_build < 0.5 and (state, reason) == self._last_state:
            return False
        self._last_state = (state, reason)
        self._last_build = now
        jpeg = None
        if fresh:
            self._seen = snap.seq
            if snap.frame is not None:
                jpeg = self._encode(src, snap.frame)
            if snap.t >= self._wd_next:
                self._sample_wd(src, snap.t)
        self._take_series(src, src.series.n)  # n is bumped after each sample is written
        doc: dict[str, Any] = {"state": state, "reason": reason, "kind": src.kind,
                               "health": {k: _num(v) if isinstance(v, float) else v
                                          for k, v in src.health().items()},
                               "geometry": src.geometry, "dt": src.dt,
                               "view": {"frames_encoded": self.frames_encoded,
                                        "frames_dropped": self.frames_dropped,
                                        "snapshots": src.slot.published}}
        if snap is not None:
            doc.update({"seq": snap.seq, "tick": snap.tick, "t": snap.t, "E": _num(snap.e),
                        "A_P": _num(snap.a_p), "A_R": _num(snap.a_r), "flags": snap.flags,
                        "P": [_num(v) for v in snap.p]})
        body = json.dumps(doc).encode()
        with self.cond:
            if jpeg is not None:
                self.jpeg, self.jpeg_seq = jpeg, snap.seq
            doc_has_frame = self.jpeg is not None
            self.state_json = body[:-1] + (b', "frame_seq": %d}' % self.jpeg_seq
                                           if doc_has_frame else b', "frame_seq": null}')
            self.version += 1
            self.cond.notify_all()
        return True

    def _encode(self, src: Any, ref: tuple[int, int]) -> bytes | None:
        import cv2

        frame = src.frames.get(ref)
        if frame is None:
            self.frames_dropped += 1
            return None
        ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok or not src.frames.valid(ref):  # rewritten while encoding: a torn frame
            self.frames_dropped += 1
            return None
        self.frames_encoded += 1
        return buf.tobytes()

    def _take_series(self, src: Any, upto: int) -> None:
        ticks, vals, _ = src.series.copy_range(self._series_n, upto)
        self._series_n = upto
        cap = self._hist_t.size
        with self.cond:
            for t, v in zip(ticks, vals):
                k = self.hist_n % cap
                self._hist_t[k] = t * src.dt
                self._hist_v[k] = v
                self.hist_n += 1

    def _sample_wd(self, src: Any, t: float) -> None:
        learner = src.learner
        if learner is None:
            return
        wd = [float(x) for x in learner.network.weight_distance()]
        with self.cond:
            self.wd_t.append(float(t))
            self.wd.append(wd)
            if len(self.wd_t) >= _WD_MAX:
                self.wd_t, self.wd = self.wd_t[::2], self.wd[::2]
                self._wd_every *= 2
                self.wd_epoch += 1
        self._wd_next = t + self._wd_every

    # ------------------------------------------------------------------ for clients
    def series_since(self, cursor: int) -> tuple[dict[str, Any], int]:
        """The plot samples a client has not had yet (``cursor``: samples it has), and the new cursor."""
        with self.cond:
            n, cap = self.hist_n, self._hist_t.size
            start = max(cursor, n - cap)
            idx = np.arange(start, n) % cap if cap else np.arange(0)
            t = self._hist_t[idx].round(4).tolist()
            v = self._hist_v[idx]
        return {"t": t, "E": v[:, 0].tolist(), "A_P": v[:, 1].tolist(),
                "A_R": v[:, 2].tolist(), "reset": start != cursor}, n

    def wd_since(self, epoch: int, count: int) -> tuple[dict[str, Any], int, int]:
        """Weight-distance samples after the client's ``count`` (all of them on a new epoch)."""
        with self.cond:
            if epoch != self.wd_epoch:
                count = 0
            out = {"t": self.wd_t[count:], "d": self.wd[count:], "reset": count == 0}
            return out, self.wd_epoch, len(self.wd_t)

"""The loop-to-server hand-over: a single snapshot slot and a seqlock ring of frame buffers.

One writer (the control loop) and any number of readers (the view's threads).
The writer never takes a lock and never waits: :meth:`SnapshotSlot.publish`
replaces one reference (atomic under the GIL), and :meth:`FrameRing.put`
copies the frame into the oldest of a few preallocated buffers, bracketing the
copy with a generation counter (odd while writing).  A reader that finds the
generation changed after it used a buffer drops that frame: a slow reader gets
dropped frames, never a torn one, and never slows the writer.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Snapshot", "SnapshotSlot", "FrameRing"]


@dataclass(frozen=True)
class Snapshot:
    """What the loop hands over at one tick (everything else the reader derives itself).

    ``n_series`` is how many per-tick samples the observer had written at that
    tick; ``frame`` is ``(buffer, generation)`` in the :class:`FrameRing`, or None.
    """

    seq: int
    tick: int
    t: float
    e: float
    a_p: float
    a_r: float
    flags: int
    p: np.ndarray
    n_series: int
    frame: tuple[int, int] | None


class SnapshotSlot:
    """Holds only the newest :class:`Snapshot`; older ones are overwritten, unread or not."""

    def __init__(self) -> None:
        self._snap: Snapshot | None = None
        self.published = 0

    def publish(self, snap: Snapshot) -> None:
        """Replace the slot's content (one reference store; never blocks)."""
        self._snap = snap
        self.published += 1

    def latest(self) -> Snapshot | None:
        """The newest snapshot, or None before the first."""
        return self._snap


class FrameRing:
    """``n`` preallocated frame buffers written round-robin under a per-buffer seqlock.

    Parameters
    ----------
    n : int
        Number of buffers (>= 2); a reader has ``n - 1`` publish intervals to use a
        frame before it is overwritten.
    """

    def __init__(self, n: int = 3) -> None:
        if int(n) < 2:
            raise ValueError(f"n must be at least 2, got {n!r}")
        self._bufs: list[np.ndarray | None] = [None] * int(n)
        self._gen = [0] * int(n)
        self._next = 0

    def put(self, frame: np.ndarray) -> tuple[int, int]:
        """Copy ``frame`` into the next buffer; returns ``(buffer, generation)``."""
        k = self._next
        self._next = (k + 1) % len(self._bufs)
        buf = self._bufs[k]
        if buf is None or buf.shape != frame.shape or buf.dtype != frame.dtype:
            buf = self._bufs[k] = np.empty_like(frame)  # once per buffer (or on a size change)
        self._gen[k] += 1  # odd: being written
        np.copyto(buf, frame)
        self._gen[k] += 1
        return k, self._gen[k]

    def get(self, ref: tuple[int, int]) -> np.ndarray | None:
        """The buffer of ``ref`` if it still holds that frame, else None (overwritten)."""
        k, g = ref
        return self._bufs[k] if self._gen[k] == g else None

    def valid(self, ref: tuple[int, int]) -> bool:
        """True while the buffer of ``ref`` has not been rewritten (check after using it)."""
        return self._gen[ref[0]] == ref[1]

    def __len__(self) -> int:
        return len(self._bufs)

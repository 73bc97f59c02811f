"""Feeding a live :class:`~fleet.viewer.scene.FleetScene` without slowing the run.

Drawing one instant sends one Meshcat command per moving node (robot links,
markers, traces, graph edges: ~27 for four two-link arms), each a ZeroMQ
round trip to the server. Drawn at every recorded sample from the simulation
loop, that made ``demos/two_link_fleet.toml`` about 6 times slower.

:class:`LiveFeed` decouples the two: the simulation thread only appends the
sample (t, q list, points) to a queue (a copy, O(size of the state)); a
daemon thread wakes at a fixed wall-clock ``rate`` (default 20 Hz, below the
browser's 60 Hz, so no frame is sent that the browser could not show), gives
the queued samples the fading traces need (one per half ghost spacing of run
time) to the scene and draws the newest one. ZeroMQ
waits release the GIL, so the run goes on meanwhile. A viewer that fails (the
server gone) stops the feed with one warning; the run is not affected.

Given a :class:`~fleet.viewer.scene.FleetScene` directly, the drawing (~5-12 ms
of Python per frame) still shares the GIL with the run (measured +25-30 % on
``demos/two_link_fleet.toml``); ``fleet run --view`` therefore gives it a scene
that forwards each frame to a drawing process (:mod:`fleet.viewer.drawer`).
"""

from __future__ import annotations

import threading
import warnings
from collections import deque

import numpy as np

DEFAULT_RATE = 20.0  # [Hz] frames sent per second of wall time
MAX_PENDING = 2000  # samples kept between two frames (older ones only thin the traces)


class LiveFeed:
    """Send a scene's frames from a background thread at ``rate`` frames per second.

    Args:
        scene: a live :class:`~fleet.viewer.scene.FleetScene` (only this feed's
            thread may use it until :meth:`close`).
        rate: frames per second of wall time [Hz], > 0.
    """

    def __init__(self, scene, rate: float = DEFAULT_RATE):
        if not rate > 0:
            raise ValueError(f"rate must be > 0 frames per second, got {rate}")
        self.scene, self.period = scene, 1.0 / float(rate)
        self._pending: deque = deque(maxlen=MAX_PENDING)
        self._stop = threading.Event()
        self._lock = threading.Lock()  # held while the thread draws
        self.frames_sent = 0
        self._fed = -float("inf")  # run time of the last sample given to the traces
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, name="fleet-live-viewer", daemon=True)
        self._thread.start()

    def __call__(self, t: float, qs, points, target=None) -> None:
        """Queue one sample (the simulator's ``on_sample`` callback; ``target``: x*(t) when it moves)."""
        if self.error is None:
            self._pending.append(
                (float(t), [np.array(q, dtype=float) for q in qs], None if points is None else np.array(points),
                 None if target is None else np.array(target, dtype=float))
            )

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            self._draw()

    def _draw(self) -> None:
        with self._lock:
            if self.error is not None or not self._pending:
                return
            items = []
            while self._pending:
                items.append(self._pending.popleft())
            try:
                for t, qs, pts, tgt in self._thinned(items[:-1]):
                    self.scene.show(qs, pts, t, target=tgt)  # feeds the traces; draws only if due
                t, qs, pts, tgt = items[-1]
                self.scene.show(qs, pts, t, force=True, target=tgt)
                self.frames_sent += 1
            except Exception as exc:  # noqa: BLE001 - the viewer must never end the run
                self.error = exc
                warnings.warn(f"the live viewer stopped: {exc}", RuntimeWarning, stacklevel=1)

    def _thinned(self, items: list) -> list:
        """The samples the traces need: one per half spacing of the ghosts in run time
        (``trace_window / (2 trace)``), so a run far faster than real time costs no more."""
        trace = int(getattr(self.scene, "trace", 0))
        if trace <= 0:
            return []
        step = float(self.scene.trace_window) / (2 * trace)
        out = []
        for item in items:
            if item[0] >= self._fed + step:
                out.append(item)
                self._fed = item[0]
        return out

    def close(self) -> None:
        """Stop the thread and draw the newest queued sample (idempotent)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self._draw()

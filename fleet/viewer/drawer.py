"""The live viewer of ``fleet run --view``, drawn by a process of its own.

Drawing one frame costs about 5-12 ms of Python (forward kinematics of every
visual, one Meshcat command per moving node). Done by a thread of the
simulating process, that time is taken from the simulation under the GIL
(measured: +25-30 % wall time for ``demos/two_link_fleet.toml`` at 20 frames
per second; drawn at every sample from the loop itself, as before, 6 times
slower). :class:`LiveViewer` moves it out:

- this process starts the Meshcat server (:class:`~fleet.viewer.server.MeshcatServer`,
  loopback only) and a *drawing process* (``python -m fleet.viewer.drawer``, fed
  pickled samples on its standard input), which builds the
  :class:`~fleet.viewer.scene.FleetScene` itself and draws what it is sent;
- the simulation only queues its samples (:meth:`LiveViewer.__call__`, a copy);
  a thread here sends, at a fixed wall-clock ``rate`` (default 20 Hz, below the
  browser's 60), the newest sample plus the few the fading traces need
  (:class:`~fleet.viewer.feed.LiveFeed`) down a pipe: microseconds per frame;
- the drawing process merges whatever reached it while it was busy, so it
  never falls behind, and exits when its input closes (this process ended, or
  was killed: no cleanup is needed for it to go).

The run waits for the drawing process to have built the scene (as it did when
it drew the scene itself), so that start-up does not overlap it, and both the
drawing process and the server run at a lower CPU priority (nice 10, and the
same for their autogroup on Linux, since each is in a session of its own):
``demos/two_link_fleet.toml`` takes 1.15-1.19 s of wall time with ``--view``,
1.10-1.16 s without, on a shared 2-core machine.

A drawing process that fails prints one ``fleet: warning:`` line and stops;
the run goes on.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import threading
import warnings

from .feed import DEFAULT_RATE, LiveFeed
from .server import MeshcatServer

FINISH_TIMEOUT = 60.0  # [s] for the drawing process to draw the last frame and exit
READY_TIMEOUT = 60.0  # [s] for the drawing process to build the scene before the run starts


class _PipeScene:
    """What :class:`LiveFeed` draws into: batches of samples pickled down a pipe."""

    def __init__(self, stream, trace: int, trace_window: float):
        self.stream, self.trace, self.trace_window = stream, trace, trace_window
        self._batch: list = []

    def show(self, qs, points=None, t=None, *, force: bool = False, target=None) -> None:
        self._batch.append((t, qs, points, target))
        if force:
            batch, self._batch = self._batch, []
            pickle.dump(batch, self.stream, protocol=pickle.HIGHEST_PROTOCOL)
            self.stream.flush()


class LiveViewer:
    """A loopback Meshcat server and a drawing process fed at a fixed rate.

    Args:
        system: the :class:`~fleet.loop.system.FleetSystem` being simulated.
        rate: frames per second of wall time [Hz].

    Attributes:
        url: the web address to open.
    """

    def __init__(self, system, rate: float = DEFAULT_RATE):
        from .live import scene_arguments

        robots, names, kwargs = scene_arguments(system)
        # x*(t) of a moving target ([formation.path]), sent with every sample; None: it stays where drawn
        self._target_at = system.target_at if system.path is not None and "target" in kwargs else None
        spec = (
            [(str(rb.source.urdf), rb.base.position.tolist(), rb.base.rotation.tolist(), list(rb.locked_joints))
             for rb in robots],
            list(names),
            kwargs,
        )
        self.server = MeshcatServer()
        self.url = self.server.web_url
        self._proc: subprocess.Popen | None = None
        self._feed: LiveFeed | None = None
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "fleet.viewer.drawer"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                start_new_session=True,  # Ctrl-C is the run's to handle; the drawer ends at EOF
            )
            assert self._proc.stdin is not None
            pickle.dump((spec, self.server.zmq_url), self._proc.stdin)
            self._proc.stdin.flush()
            self._wait_ready()
            self._feed = LiveFeed(_PipeScene(self._proc.stdin, trace=8, trace_window=2.0), rate)
        except BaseException:
            self.close()
            raise

    def _wait_ready(self) -> None:
        """Wait until the drawing process has built the scene (it prints ``ready``), so that
        its start-up (imports, meshes: 1-2 s of CPU) does not overlap the run; as the
        scene was built before the run when this process drew it itself."""
        import select

        assert self._proc is not None and self._proc.stdout is not None
        ready, _, _ = select.select([self._proc.stdout], [], [], READY_TIMEOUT)
        if ready:
            self._proc.stdout.readline()  # "ready", or "" if it stopped (it said why on stderr)
        self._proc.stdout.close()

    @property
    def period(self) -> float:
        """Seconds of wall time between two frames."""
        return self._feed.period if self._feed is not None else 1.0 / DEFAULT_RATE

    @property
    def drawer_pid(self) -> int | None:
        """Process id of the drawing process."""
        return None if self._proc is None else self._proc.pid

    def __call__(self, t: float, qs, points) -> None:
        """Queue one sample (the simulator's ``on_sample``)."""
        if self._feed is not None:
            self._feed(t, qs, points, None if self._target_at is None else self._target_at(t))

    def finish(self) -> None:
        """Send the last sample, let the drawing process draw it and exit (idempotent)."""
        feed, self._feed = self._feed, None
        if feed is None or self._proc is None:
            return
        try:
            feed.close()
        except (OSError, ValueError):  # the drawing process is gone already
            pass
        self._close_input()
        try:
            self._proc.wait(FINISH_TIMEOUT)
        except subprocess.TimeoutExpired:
            pass

    def _close_input(self) -> None:
        stdin = None if self._proc is None else self._proc.stdin
        if stdin is not None and not stdin.closed:
            try:
                stdin.close()
            except OSError:
                pass

    def close(self) -> None:
        """Stop the drawing process and the server (idempotent)."""
        feed, self._feed = self._feed, None
        if feed is not None:
            feed._stop.set()
        self._close_input()
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self.server.stop()


NICENESS = 10  # the viewer is best effort: on a busy machine the simulation gets the CPU first


def lower_priority() -> None:
    """Lower this process's CPU priority by :data:`NICENESS` (best effort).

    On Linux with autogroups, a process in a session of its own competes with
    the run's session as a group, whatever its nice value, so the group's nice
    (``/proc/self/autogroup``) is lowered too.
    """
    try:
        os.nice(NICENESS)
    except (AttributeError, OSError):  # pragma: no cover - not on this platform / not allowed
        pass
    try:
        with open("/proc/self/autogroup", "w") as f:
            f.write(str(NICENESS))
    except OSError:  # no autogroups, or not allowed
        pass


class _Inbox:
    """Batches read from a stream by a thread; ``take`` returns all that came, or waits."""

    def __init__(self, stream):
        self.items: list = []
        self.done = False
        self._cv = threading.Condition()
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream) -> None:
        while True:
            try:
                batch = pickle.load(stream)
            except (EOFError, OSError, pickle.UnpicklingError):
                batch = None
            with self._cv:
                if batch is None:
                    self.done = True
                else:
                    self.items += batch
                self._cv.notify()
            if batch is None:
                return

    def take(self) -> tuple[list, bool]:
        with self._cv:
            while not self.items and not self.done:
                self._cv.wait()
            items, self.items = self.items, []
            return items, self.done


def main() -> int:
    """The drawing process: build the scene on the server, draw the samples read from stdin."""
    lower_priority()
    warnings.showwarning = lambda message, *args, **kwargs: print(
        f"fleet: warning: {message}", file=sys.stderr, flush=True
    )
    scene = None
    stdin = sys.stdin.buffer
    try:
        import numpy as np

        from ..robot import Robot
        from ..robot.placement import Placement
        from .scene import FleetScene
        from .server import connect

        (sources, names, kwargs), zmq_url = pickle.load(stdin)
        robots = [
            Robot.load(urdf, base=Placement(np.array(p), np.array(rot)), locked_joints=locked)
            for urdf, p, rot, locked in sources
        ]
        scene = FleetScene(robots, names, vis=connect(zmq_url), **kwargs)
        scene._owns_vis = True
        print("ready", flush=True)
        sys.stdout.close()
        inbox = _Inbox(stdin)
        while True:
            items, done = inbox.take()
            if items:
                for t, qs, pts, tgt in items[:-1]:
                    scene.show(qs, pts, t, target=tgt)  # the traces
                t, qs, pts, tgt = items[-1]
                scene.show(qs, pts, t, force=True, target=tgt)
            if done:
                break
    except (EOFError, KeyboardInterrupt):  # the run's process is gone, or Ctrl-C reached us too
        pass
    except Exception as exc:  # noqa: BLE001 - one line, never a traceback from the viewer
        print(f"fleet: warning: the live viewer stopped: {exc}", file=sys.stderr, flush=True)
    finally:
        if scene is not None:
            try:
                drain = getattr(scene.vis.window, "drain", None)
                if drain is not None:
                    drain()
            except Exception:  # noqa: BLE001, S110 - the server may be gone already
                pass
            scene.close()
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())

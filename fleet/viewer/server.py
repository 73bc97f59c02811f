"""A local Meshcat server owned by the process that started it.

Meshcat's own launcher leaves the server's output pipes unread (a long session
can fill them and stall the server) and prints the URL itself. This one sends
the server's output to a temporary file, reads the two address lines from it,
binds both its sockets to 127.0.0.1 (:mod:`fleet.viewer.loopback`; meshcat's own
module serves the web page on every interface) and stops the server when
:meth:`MeshcatServer.stop` is called, when the object is garbage collected, or at
interpreter exit; the server also exits by itself within
0.2 s once the process that started it is gone (SIGTERM, SIGKILL, a crash).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import weakref

import meshcat
import umsgpack
import zmq
from meshcat.visualizer import ViewerWindow

from ..errors import FleetError

START_TIMEOUT = 30.0  # [s] for the server to print its addresses
REPLY_TIMEOUT = 20.0  # [s] for the server to acknowledge one command


def _stop(proc: subprocess.Popen, log) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    log.close()


class MeshcatServer:
    """A ``meshcat-server`` subprocess on 127.0.0.1 (zmq from port 6000, web from 7000).

    Attributes:
        zmq_url: e.g. ``tcp://127.0.0.1:6000``.
        web_url: e.g. ``http://127.0.0.1:7000/static/``.
    """

    def __init__(self, timeout: float = START_TIMEOUT):
        # meshcat's own server module listens on every interface: see fleet/viewer/loopback.py
        cmd = [sys.executable, "-u", "-m", "fleet.viewer.loopback", "--parent", str(os.getpid())]
        # stdout goes to an unlinked temporary file: nothing can fill up and stall the server
        self._log = tempfile.TemporaryFile()
        self._proc = subprocess.Popen(
            cmd,
            stdout=self._log,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        self._finalizer = weakref.finalize(self, _stop, self._proc, self._log)
        try:
            urls = self._read_urls(timeout)
        except BaseException:
            self._finalizer()
            raise
        self.zmq_url, self.web_url = urls["zmq_url"], urls["web_url"]

    @property
    def pid(self) -> int:
        """Process id of the server."""
        return self._proc.pid

    @property
    def running(self) -> bool:
        """True until the server process has exited."""
        return self._proc.poll() is None

    def _read_urls(self, timeout: float) -> dict[str, str]:
        deadline = time.monotonic() + timeout
        while True:
            self._log.seek(0)
            urls = {}
            for raw in self._log.read().decode("utf-8", "replace").splitlines():
                key, _, value = raw.strip().partition("=")
                if key in ("zmq_url", "web_url"):
                    urls[key] = value
            if len(urls) == 2:
                return urls
            if self._proc.poll() is not None:
                raise FleetError(
                    f"the Meshcat server exited with code {self._proc.returncode} before starting"
                )
            if time.monotonic() > deadline:
                raise FleetError(f"the Meshcat server did not start within {timeout:.0f} s")
            time.sleep(0.05)

    def visualizer(self) -> meshcat.Visualizer:
        """A client connected to this server."""
        return connect(self.zmq_url)

    def stop(self) -> None:
        """Stop the server (idempotent)."""
        self._finalizer()


def connect(zmq_url: str, timeout: float = REPLY_TIMEOUT) -> meshcat.Visualizer:
    """A client of a running Meshcat server, without meshcat's printout.

    A server that does not answer within ``timeout`` [s] makes the call raise
    :class:`~fleet.errors.FleetError` instead of hanging forever.

    Raises:
        FleetError: nothing answers at ``zmq_url``.
    """
    return meshcat.Visualizer(window=_TimedWindow(zmq_url, timeout))


class _TimedWindow(ViewerWindow):
    """meshcat's ViewerWindow with a reply timeout, and silent (no URL printout)."""

    def __init__(self, zmq_url: str, timeout: float):  # not ViewerWindow's: it prints
        self.server_proc, self.zmq_socket = None, None
        self._dealer: zmq.Socket | None = None  # for send_many
        self._in_flight = 0
        self.zmq_url, self.timeout = zmq_url, float(timeout)
        self.connect_zmq()
        self.web_url = self.request_web_url()
        self.connect_zmq()  # as ViewerWindow does after asking for the URL

    def connect_zmq(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
        super().connect_zmq()
        sock = self.zmq_socket
        assert sock is not None  # set by ViewerWindow.connect_zmq
        sock.setsockopt(zmq.RCVTIMEO, int(self.timeout * 1000))
        sock.setsockopt(zmq.LINGER, 0)

    def _ask(self, call):
        self.drain()  # the server has then handled every pipelined command before this one
        try:
            return call()
        except zmq.Again:
            self.connect_zmq()  # a REQ socket that missed its reply cannot send again
            raise FleetError(
                f"the Meshcat server at {self.zmq_url} did not answer within {self.timeout:g} s"
            ) from None

    def request_web_url(self) -> str:
        return self._ask(super().request_web_url)

    def send(self, command) -> None:
        self._ask(lambda: ViewerWindow.send(self, command))

    def send_many(self, commands) -> None:
        """Send commands pipelined, without waiting for their replies.

        meshcat's REQ socket waits for one reply per command (a round trip
        each, and in a threaded caller a hand-over of the GIL each). A DEALER
        socket on the same server may have many requests in flight; the
        server's REP socket answers them in order. The replies of one batch
        are collected when the next batch is sent (by then they have arrived:
        no waiting, no GIL hand-over), so at most one batch is ever in flight.
        A server that does not answer within the timeout of :meth:`send`
        raises :class:`~fleet.errors.FleetError`.
        """
        if self._dealer is None:
            dealer = self.context.socket(zmq.DEALER)
            dealer.setsockopt(zmq.LINGER, 0)
            dealer.connect(self.zmq_url)
            self._dealer, self._in_flight = dealer, 0
        self.drain()
        sock = self._dealer
        assert sock is not None  # drain() drops it only after a timeout, which raised
        for command in commands:
            data = command.lower()
            sock.send_multipart([b"", data["type"].encode("utf-8"), data["path"].encode("utf-8"),
                                 umsgpack.packb(data)])
            self._in_flight += 1

    def drain(self, block: bool = True) -> None:
        """Collect the replies of the batch in flight (wait for them if ``block``)."""
        sock = self._dealer
        if sock is None:
            return
        while self._in_flight:
            try:
                sock.recv_multipart(zmq.NOBLOCK)
                self._in_flight -= 1
                continue
            except zmq.Again:
                pass
            if not block:
                return
            if not sock.poll(int(self.timeout * 1000)):
                sock.close(linger=0)
                self._dealer = None  # late replies may still come: never reuse the socket
                raise FleetError(f"the Meshcat server at {self.zmq_url} did not answer within {self.timeout:g} s")

    def get_scene(self) -> str:
        return self._ask(super().get_scene)


def disconnect(vis: meshcat.Visualizer) -> None:
    """Close a client's zmq socket (meshcat has no close of its own)."""
    for name in ("zmq_socket", "_dealer"):
        sock = getattr(vis.window, name, None)
        if sock is not None and not sock.closed:
            sock.close(linger=0)

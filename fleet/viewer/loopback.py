"""``python -m fleet.viewer.loopback --parent PID``: meshcat's server, loopback only.

meshcat 0.3.2's ``meshcat.servers.zmqserver`` binds its ZeroMQ socket to
127.0.0.1 but calls Tornado's ``Application.listen(port)`` with no address,
so the web server (and its websocket, which streams the whole scene) listens
on every interface (0.0.0.0 and ::). This entry point runs the same bridge
with ``listen`` bound to ``127.0.0.1``.

It also watches the process that started it (``--parent``): when that process
is gone (normal end, Ctrl-C, SIGTERM, SIGKILL, a crash), the server exits
within :data:`WATCH_PERIOD` seconds, so no server outlives its run.
"""

from __future__ import annotations

import argparse
import os
import sys

HOST = "127.0.0.1"
WATCH_PERIOD = 0.2  # [s] between checks that the parent process is alive


def _parent_alive(pid: int) -> bool:
    if os.getppid() != pid:  # re-parented: the parent has exited
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - exists, owned by someone else
        return True
    return True


def main(argv: list[str] | None = None) -> int:
    """Start the bridge on 127.0.0.1, print ``zmq_url=`` and ``web_url=``, serve."""
    import tornado.ioloop
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parent", type=int, required=True, help="exit when this process is gone")
    args = parser.parse_args(argv)
    for path in (None, "/proc/self/autogroup"):  # best effort, like fleet.viewer.drawer.lower_priority
        try:
            if path is None:
                os.nice(10)
            else:
                with open(path, "w") as f:
                    f.write("10")
        except OSError:
            pass

    class LoopbackBridge(ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kw: listen(port, address=HOST, **kw)
            return app

    bridge = LoopbackBridge(host=HOST)
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}")
    sys.stdout.flush()

    def watch() -> None:
        if not _parent_alive(args.parent):
            bridge.ioloop.stop()

    tornado.ioloop.PeriodicCallback(watch, WATCH_PERIOD * 1000).start()
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The live viewer listens on loopback only, and no server outlives its run.

The listening sockets are read from the operating system (psutil), not from
what meshcat says: meshcat 0.3.2's own server listens on every interface.
"""

from __future__ import annotations

import ipaddress
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

from fleet.viewer.server import MeshcatServer

REPO = Path(__file__).resolve().parents[1]
EXIT_WAIT = 30.0  # [s] most we wait for a process to exit (a hang, not a speed limit)


def _listening(pid: int) -> list:
    return [c.laddr for c in psutil.Process(pid).net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]


def _viewer_servers() -> list[psutil.Process]:
    """This test process's descendants that run fleet's Meshcat server."""
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if "fleet.viewer.loopback" in " ".join(p.cmdline()):
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def _assert_loopback_only(pid: int) -> None:
    addrs = _listening(pid)
    assert len(addrs) >= 2, addrs  # the zmq socket and the web server
    for a in addrs:
        assert ipaddress.ip_address(a.ip).is_loopback, f"the viewer listens on {a.ip}:{a.port}"


def _gone(procs) -> bool:
    _, alive = psutil.wait_procs(procs, timeout=EXIT_WAIT)
    return not alive


def test_server_binds_loopback_and_stop_frees_its_ports():
    server = MeshcatServer()
    try:
        _assert_loopback_only(server.pid)
        ports = {a.port for a in _listening(server.pid)}
        assert server.web_url.startswith("http://127.0.0.1:")
    finally:
        proc = psutil.Process(server.pid)
        server.stop()
    assert _gone([proc])
    still = {c.laddr.port for c in psutil.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN}
    assert not (ports & still)


@pytest.mark.slow
def test_server_exits_when_its_parent_is_killed(tmp_path):
    """SIGKILL of the process that started the server (no cleanup can run there)."""
    code = (
        "import sys, time\n"
        "from fleet.viewer.server import MeshcatServer\n"
        "s = MeshcatServer()\n"
        "print(s.pid, flush=True)\n"
        "time.sleep(600)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        server = psutil.Process(int(parent.stdout.readline()))
        _assert_loopback_only(server.pid)
        parent.kill()
        parent.wait(EXIT_WAIT)
        assert _gone([server])
    finally:
        parent.kill()
        parent.stdout.close()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_fleet_run_view_leaves_no_server_after_a_signal(tmp_path, sig):
    cmd = [
        sys.executable, "-m", "fleet", "run", str(REPO / "demos" / "two_link_fleet.toml"),
        "--out", str(tmp_path / "run"), "--view", "--no-plots", "--quiet",
        "--set", "simulation.duration=600",
    ]  # fmt: skip
    run = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
    try:
        line = run.stderr.readline()
        assert "live viewer at http://127.0.0.1:" in line, line
        servers = _viewer_servers()
        assert len(servers) == 1
        _assert_loopback_only(servers[0].pid)
        run.send_signal(sig)
        run.wait(EXIT_WAIT)
        assert _gone(servers)
        assert run.returncode != 0
    finally:
        run.kill()
        run.stderr.close()


def test_an_exception_during_a_viewed_run_stops_the_server(tmp_path, monkeypatch):
    import fleet.simulation
    from fleet.cli import main

    started = []

    def boom(*args, **kwargs):
        started.extend(_viewer_servers())
        raise RuntimeError("boom inside the simulator")

    monkeypatch.setattr(fleet.simulation, "simulate", boom)
    with pytest.raises(RuntimeError, match="boom"):
        main(["run", str(REPO / "demos" / "two_link_fleet.toml"), "--out", str(tmp_path / "r"), "--view", "--quiet"])
    assert len(started) == 1
    assert _gone(started)
    assert not _viewer_servers()

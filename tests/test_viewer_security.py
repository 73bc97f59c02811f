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


def _viewer_servers(module: str = "fleet.viewer.loopback") -> list[psutil.Process]:
    """This test process's descendants that run fleet's Meshcat server (or ``module``)."""
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if module in " ".join(p.cmdline()):
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def _viewer_processes() -> list[psutil.Process]:
    """The servers and the drawing processes of live viewers."""
    return _viewer_servers() + _viewer_servers("fleet.viewer.drawer")


def _assert_loopback_only(pid: int) -> None:
    addrs = _listening(pid)
    assert len(addrs) >= 2, addrs  # the zmq socket and the web server
    for a in addrs:
        assert ipaddress.ip_address(a.ip).is_loopback, f"the viewer listens on {a.ip}:{a.port}"


def _gone(procs) -> bool:
    _, alive = psutil.wait_procs(procs, timeout=EXIT_WAIT)
    return not alive


def test_server_binds_loopback_and_stops():
    server = MeshcatServer()
    try:
        _assert_loopback_only(server.pid)
        assert server.web_url.startswith("http://127.0.0.1:")
    finally:
        proc = psutil.Process(server.pid)
        server.stop()
    assert _gone([proc])  # its sockets went with it (other jobs on the machine may use the same ports)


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
        drawers = _viewer_servers("fleet.viewer.drawer")
        assert len(drawers) == 1 and not _listening(drawers[0].pid)  # a client only
        run.send_signal(sig)
        run.wait(EXIT_WAIT)
        assert _gone(servers + drawers)
        assert run.returncode != 0
    finally:
        run.kill()
        run.stderr.close()


def test_an_exception_during_a_viewed_run_stops_the_server(tmp_path, monkeypatch):
    import fleet.loop.simulation
    from fleet.cli.main import main

    started = []

    def boom(*args, **kwargs):
        started.extend(_viewer_processes())
        raise RuntimeError("boom inside the simulator")

    monkeypatch.setattr(fleet.loop.simulation, "simulate", boom)
    with pytest.raises(RuntimeError, match="boom"):
        main(["run", str(REPO / "demos" / "two_link_fleet.toml"), "--out", str(tmp_path / "r"), "--view", "--quiet"])
    assert len(started) == 2  # the server and the drawing process
    assert _gone(started)
    assert not _viewer_processes()


def test_live_viewer_draws_the_last_sample_from_its_own_process():
    """The drawing process builds the scene and the server holds the last state sent."""
    import base64
    import re

    import numpy as np
    import umsgpack

    from fleet.io.build import build_system
    from fleet.io.scenario import load_scenario
    from fleet.viewer.drawer import LiveViewer
    from fleet.viewer.server import connect

    system, _ = build_system(load_scenario(REPO / "demos" / "paper_simple_do.toml"))
    viewer = LiveViewer(system, rate=50.0)
    try:
        final = np.array([[10.0 * k + 1.0, -7.5] for k in range(system.N)])
        for n in range(101):
            pts = final * n / 100
            viewer(0.01 * n, [p.copy() for p in pts], pts)
        viewer.finish()
        assert viewer._proc.returncode == 0
        page = connect(viewer.server.zmq_url).window.get_scene()
    finally:
        proc = psutil.Process(viewer.server.pid)
        viewer.close()
    assert _gone([proc])
    sent = {}
    for chunk in re.findall(r"base64,([A-Za-z0-9+/=]+)", page):
        try:
            cmd = umsgpack.unpackb(base64.b64decode(chunk))
        except umsgpack.UnpackException:  # some objects' extension data; not transforms
            continue
        if isinstance(cmd, dict) and cmd.get("type") == "set_transform":
            sent[cmd["path"]] = np.frombuffer(cmd["matrix"], dtype=np.float32) if isinstance(
                cmd["matrix"], bytes) else np.asarray(cmd["matrix"], dtype=float)
    for k, agent in enumerate(system.agents):
        T = sent[f"/meshcat/fleet/{agent.name}/points/0"].reshape(4, 4, order="F")
        np.testing.assert_allclose(T[:2, 3], final[k], atol=1e-4)

"""LocalServer and find_server_binary: discovery order, health wait, stop on exit."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from explorer_client import ExplorerClient, LocalServer, ServerBinaryNotFound, ServerStartError, Unavailable
from explorer_client.local_server import SERVER_BIN_ENV, find_server_binary

from .conftest import CALL_TIMEOUT


def test_env_var_wins(server: LocalServer, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    link = tmp_path / "my-explorer-server"
    link.symlink_to(server.binary)
    monkeypatch.setenv(SERVER_BIN_ENV, str(link))
    assert find_server_binary() == server.binary.resolve()


def test_env_var_that_is_not_a_binary_is_an_error(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(SERVER_BIN_ENV, str(tmp_path / "missing"))
    with pytest.raises(ServerBinaryNotFound, match=SERVER_BIN_ENV):
        find_server_binary()


def test_falls_back_to_path_then_the_repository(server: LocalServer, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(SERVER_BIN_ENV, raising=False)
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "explorer-server").symlink_to(server.binary)
    monkeypatch.setenv("PATH", f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}")
    assert find_server_binary() == server.binary.resolve()
    # Off PATH: the repository's target/release or target/debug, found above the package or
    # above the working directory (here a repository-shaped folder with only a debug build).
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    repo = tmp_path / "repo"
    (repo / "server").mkdir(parents=True)
    (repo / "Cargo.toml").write_text("[workspace]\n")
    (repo / "target" / "debug").mkdir(parents=True)
    (repo / "target" / "debug" / "explorer-server").symlink_to(server.binary)
    monkeypatch.chdir(repo)
    found = find_server_binary()
    assert found.name == "explorer-server" and found.parent.name in ("release", "debug")
    assert found.parent.parent.name == "target"


def test_a_server_that_exits_is_reported_with_its_log() -> None:
    with pytest.raises(ServerStartError, match="max-batch"):
        LocalServer(args=["--max-batch", "0"], startup_timeout=20).start()


def test_stop_ends_the_process() -> None:
    srv = LocalServer().start()
    pid, address = srv.pid, srv.address
    assert srv.running and pid is not None
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        assert client.health()
    srv.stop()
    assert not srv.running
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    with pytest.raises(Unavailable):
        ExplorerClient(address, connect_timeout=1.0)


def _wait_unreachable(address: str, seconds: float) -> bool:
    host, port = address.rsplit(":", 1)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        with socket.socket() as s:
            s.settimeout(0.5)
            if s.connect_ex((host, int(port))) != 0:
                return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize("ending", ["exit", "sigterm", "sigkill"])
def test_the_server_does_not_outlive_its_python(ending: str) -> None:
    # A script starts a server and then ends without stopping it: normally (the atexit hook),
    # or killed by SIGTERM or SIGKILL (the watchdog sees its pipe close).
    script = textwrap.dedent(
        """
        import sys, time
        from explorer_client import LocalServer
        srv = LocalServer().start()
        print(srv.address, flush=True)
        if sys.argv[1] != "exit":
            time.sleep(60)
        """
    )
    child = subprocess.Popen([sys.executable, "-c", script, ending], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        address = child.stdout.readline().strip()
        assert address.startswith("127.0.0.1:")
        if ending != "exit":  # (an exiting script may already have stopped it)
            with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
                assert client.health()
        if ending == "sigterm":
            child.send_signal(signal.SIGTERM)
        elif ending == "sigkill":
            child.kill()
        child.wait(timeout=30)
        assert _wait_unreachable(address, 15.0), f"the server at {address} outlived its parent ({ending})"
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()

"""CPU affinity: pin_process pins every thread, LocalServer(cpus=...) pins the server, and bad
CPU sets are rejected with the allowed range."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from explorer_client import ExplorerClient, LocalServer
from explorer_client.affinity import cpu_set

from .conftest import CALL_TIMEOUT

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="CPU affinity is Linux only")

LAST_CPU = max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 0


def _thread_cpus(pid: int) -> dict[int, set[int]]:
    """The CPU set of every thread of process ``pid``."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out[int(tid)] = set(os.sched_getaffinity(int(tid)))
        except ProcessLookupError:
            pass
    return out


def _children(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            # pid (comm) state ppid ...: comm may hold spaces, so split after its ")".
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(entry.name))
    return kids


def test_pin_process_pins_every_thread_and_can_be_undone() -> None:
    # In a child process, so that this test run's own CPUs are left alone. The child starts
    # gRPC's threads (a channel) and one of its own before pinning.
    script = textwrap.dedent(
        f"""
        import os, threading, grpc
        from explorer_client import pin_process
        channel = grpc.insecure_channel("127.0.0.1:1")
        stop = threading.Event()
        threading.Thread(target=stop.wait).start()
        before = set(os.sched_getaffinity(0))
        def cpus():
            return [sorted(os.sched_getaffinity(int(t))) for t in os.listdir("/proc/self/task")]
        previous = pin_process({{{LAST_CPU}}})
        print(len(cpus()), all(c == [{LAST_CPU}] for c in cpus()), previous == before)
        pin_process(previous)
        print(all(set(c) == before for c in cpus()))
        stop.set()
        channel.close()
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    pinned, restored = out.stdout.split("\n")[:2]
    threads, all_pinned, returned_previous = pinned.split()
    assert int(threads) >= 2 and all_pinned == "True" and returned_previous == "True", out.stdout
    assert restored == "True", out.stdout


def test_local_server_cpus_pins_the_server() -> None:
    with LocalServer(cpus={LAST_CPU}) as srv:
        assert srv.pid is not None
        (server_pid,) = _children(srv.pid)
        threads = _thread_cpus(server_pid)
        assert len(threads) >= 2  # main thread and the runtime's workers
        assert all(cpus == {LAST_CPU} for cpus in threads.values()), threads
        with ExplorerClient(srv.address, timeout=CALL_TIMEOUT) as client:
            assert client.health()


@pytest.mark.parametrize("bad", [set(), {-1}, {os.cpu_count() or 1}, ["x"]])
def test_bad_cpu_sets_name_the_allowed_range(bad: object) -> None:
    last = (os.cpu_count() or 1) - 1
    with pytest.raises(ValueError, match=rf"cpus must be .*CPU numbers in \[0, {last}\]"):
        LocalServer(cpus=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=rf"\[0, {last}\]"):
        cpu_set(bad)  # type: ignore[arg-type]

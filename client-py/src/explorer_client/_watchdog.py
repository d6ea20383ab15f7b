"""Runs a command as its child and ends it when this process's stdin reaches end of file.

    python _watchdog.py [--cpus 0,2] /path/to/explorer-server serve --addr 127.0.0.1:PORT

:class:`~explorer_client.local_server.LocalServer` starts the server through this script with
stdin a pipe it holds open. However the parent ends — normal exit, an exception, SIGTERM,
SIGKILL — the kernel closes the pipe, this script sees EOF and stops the server (SIGTERM, then
SIGKILL after 10 s), so a notebook or test run that is killed leaves no server behind. SIGTERM
or SIGINT sent to this script are passed on to the server. The script exits with the server's
status. It is run by path, with the standard library only (no package import: it starts fast).

``--cpus LIST`` (comma-separated CPU numbers) sets this script's CPU affinity before it starts
the command, which inherits it (``LocalServer(cpus=...)``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

GRACE_SECONDS = 10.0


def _stop(child: "subprocess.Popen[bytes]") -> None:
    if child.poll() is None:
        child.terminate()
        try:
            child.wait(GRACE_SECONDS)
        except subprocess.TimeoutExpired:
            child.kill()


def main(argv: list[str]) -> int:
    if argv[:1] == ["--cpus"] and len(argv) >= 2:
        try:
            os.sched_setaffinity(0, {int(c) for c in argv[1].split(",")})
        except (ValueError, OSError) as e:
            print(f"_watchdog.py: --cpus {argv[1]}: {e}", file=sys.stderr)
            return 2
        argv = argv[2:]
    if not argv:
        print("usage: _watchdog.py [--cpus LIST] COMMAND [ARGS...]", file=sys.stderr)
        return 2
    child = subprocess.Popen(argv, stdin=subprocess.DEVNULL)

    def forward(signum: int, _frame: object) -> None:
        if child.poll() is None:
            child.send_signal(signum)

    signal.signal(signal.SIGTERM, forward)
    signal.signal(signal.SIGINT, forward)

    def watch_parent() -> None:
        sys.stdin.buffer.read()  # returns at EOF: the parent closed the pipe or is gone
        _stop(child)

    threading.Thread(target=watch_parent, daemon=True).start()
    while True:
        try:
            return child.wait()
        except KeyboardInterrupt:  # pragma: no cover - SIGINT is forwarded, not raised
            continue


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

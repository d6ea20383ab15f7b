"""CPU affinity: run an agent and its local server on the same CPU.

An environment steps in lockstep: the agent waits while the server steps, and the server
waits while the agent decodes the reply and picks the next actions. So each step wakes the
other side twice, and when the two run on different CPUs each wake-up goes to a CPU that had
nothing to do. On bare metal that costs a few microseconds; on a small VM, whose idle vCPUs
are halted and must be rescheduled by the host, it can cost more than the step itself. On the
2-vCPU development VM a 64-env vector env made about 90 k env-steps/s with client and server
free to use both CPUs, and about 170 k with both on CPU 0 (``bench/bench.py`` prints both).

Pinning costs parallelism: a server pinned to one CPU steps even large batches on that CPU,
and an agent that trains a network in the same process shares it. It pays off for
lockstep stepping of small and medium batches on a machine with few, virtual CPUs; measure
(``bench/bench.py --layout both``) before adopting it.

    from explorer_client import LocalServer, pin_process
    pin_process({0})                      # this process, every thread, and its children
    with LocalServer() as server:          # inherits CPU 0
        ...
    LocalServer(cpus={0})                  # or: only the server, on CPUs of its own

Linux only (``os.sched_setaffinity``); elsewhere these raise ``NotImplementedError``.
"""

from __future__ import annotations

import os
from typing import Iterable

__all__ = ["pin_process", "process_cpus", "cpu_set"]


def _require_affinity() -> None:
    if not hasattr(os, "sched_setaffinity"):
        raise NotImplementedError("CPU affinity needs Linux (os.sched_setaffinity)")


def process_cpus() -> set[int]:
    """The CPUs the calling thread may run on."""
    _require_affinity()
    return set(os.sched_getaffinity(0))


def cpu_set(cpus: Iterable[int], name: str = "cpus") -> set[int]:
    """``cpus`` as a set of CPU numbers, checked: non-empty, each in [0, os.cpu_count())."""
    _require_affinity()
    count = os.cpu_count() or 1
    try:
        out = {int(c) for c in cpus}
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be CPU numbers in [0, {count - 1}], got {cpus!r}") from e
    if not out or any(c < 0 or c >= count for c in out):
        raise ValueError(f"{name} must be a non-empty set of CPU numbers in [0, {count - 1}], got {sorted(out)}")
    return out


def pin_process(cpus: Iterable[int]) -> set[int]:
    """Restrict every thread of this process to ``cpus`` (gRPC's threads included, and the
    processes and threads started afterwards, such as a :class:`~explorer_client.LocalServer`
    without ``cpus``). Returns the calling thread's CPUs before, so that
    ``pin_process(previous)`` undoes it."""
    wanted = cpu_set(cpus)  # (raises NotImplementedError off Linux)
    previous = set(os.sched_getaffinity(0))
    done: set[int] = set()
    # Threads may start while this runs: go over the list until a pass finds none new.
    while True:
        try:
            tids = {int(t) for t in os.listdir("/proc/self/task")}
        except FileNotFoundError:  # no procfs: the calling thread only
            tids = {0}
        todo = tids - done
        if not todo:
            return previous
        for tid in todo:
            try:
                os.sched_setaffinity(tid, wanted)
            except ProcessLookupError:  # the thread ended in between
                pass
        done |= todo

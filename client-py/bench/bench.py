#!/usr/bin/env python3
"""Throughput of the Python client against a real server.

    client-py/.venv/bin/python client-py/bench/bench.py [--address HOST:PORT] [--seconds 5]

Without ``--address`` it starts a :class:`~explorer_client.LocalServer` (release binary
recommended: ``cargo build --release -p explorer-server``). It measures, each for
``--seconds`` after a warm-up, with random actions drawn before timing:

- ``ExplorerEnv.step`` (one env, one Step request per step on its StreamSteps stream): steps/s;
- ``ExplorerVectorEnv.step`` with ``--num-envs`` sub-envs (one StepBatch request per step on
  its stream, next-step autoreset): env-steps/s, with full infos and with ``infos="lean"``;
- for reference, the raw client paths under them: ``ExplorerClient.step`` (typed results) and
  the pipelined stream (``StepStream``, ``--pipeline`` requests in flight).

Targets (the issue): ≥ 5 000 steps/s single-env and ≥ 100 000 env-steps/s with 64 envs.

Each measurement runs in two layouts (``--layout``): ``shared``, client and server free to use
every CPU, and ``colocated``, this process (gRPC's threads included) and the local server all
on one CPU (``--cpu``), which saves each lockstep step two cross-CPU wake-ups. On a VM with few
vCPUs these are slow, and the colocated layout is much faster; see
:mod:`explorer_client.affinity`. ``GRPC_EXPERIMENTS=-event_engine_client`` in the environment
(grpcio's own switch, shown in the header) makes the client do its socket I/O on the calling
thread, which saves one more thread hop per call; see the client README.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from contextlib import ExitStack
from typing import Any, Callable

import numpy as np

from explorer_client import ExplorerClient, ExplorerEnv, ExplorerVectorEnv, FailedPrecondition, LocalServer, find_server_binary, pin_process
from explorer_client.affinity import process_cpus


CPU_US: dict[str, float] = {}
"""Client-process CPU time per call of each measurement, µs (filled by ``_timed``)."""


def _timed(fn: Callable[[int], None], seconds: float, warmup: float = 0.5, name: str = "") -> tuple[int, float]:
    """Call ``fn(i)`` for ``seconds`` after a warm-up; (calls, elapsed). Also records the
    client's CPU time per call (all its threads, gRPC's included) under ``name``."""
    end = time.perf_counter() + warmup
    i = 0
    while time.perf_counter() < end:
        fn(i)
        i += 1
    cpu = time.process_time()
    start = time.perf_counter()
    end = start + seconds
    n = 0
    while True:
        fn(i + n)
        n += 1
        if n % 64 == 0 and time.perf_counter() >= end:
            break
    elapsed = time.perf_counter() - start
    if name:
        CPU_US[name] = (time.process_time() - cpu) / n * 1e6
    return n, elapsed


def bench_env(address: str, seconds: float, level: str) -> float:
    env = ExplorerEnv(level, address=address)
    try:
        env.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, size=(4096, 2)).astype(np.float32)

        def one(i: int) -> None:
            _, _, terminated, truncated, _ = env.step(actions[i & 4095])
            if terminated or truncated:
                env.reset()

        n, dt = _timed(one, seconds, name="env_steps_per_s")
        return n / dt
    finally:
        env.close()


def bench_client_step(address: str, seconds: float, level: str) -> float:
    with ExplorerClient(address) as client:
        eid = client.create(level, seed=0)[0].episode_id
        actions = np.random.default_rng(0).uniform(-1, 1, size=(4096, 2))

        def one(i: int) -> None:
            if client.step(eid, actions[i & 4095]).done:
                client.reset(eid)

        n, dt = _timed(one, seconds, name="client_step_per_s")
        return n / dt


def bench_stream(address: str, seconds: float, level: str, pipeline: int) -> float:
    with ExplorerClient(address) as client:
        eid = client.create(level, seed=0)[0].episode_id
        actions = np.random.default_rng(0).uniform(-1, 1, size=(4096, 2)).tolist()
        with client.stream() as stream:

            def burst(i: int) -> None:
                for k in range(pipeline):
                    stream.send_step(eid, actions[(i * pipeline + k) & 4095])
                ended = False
                for _ in range(pipeline):
                    try:
                        r = stream.recv_message().step.result
                        ended = ended or r.terminated or r.truncated
                    except FailedPrecondition:  # steps pipelined past the episode's end
                        ended = True
                if ended:
                    stream.reset(eid)

            n, dt = _timed(burst, seconds)
        return n * pipeline / dt


def bench_vector(address: str, seconds: float, level: str, num_envs: int, infos: str = "full") -> float:
    envs = ExplorerVectorEnv(num_envs, level, address=address, infos=infos)
    try:
        envs.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, size=(64, num_envs, 2)).astype(np.float32)

        def one(i: int) -> None:
            envs.step(actions[i & 63])

        n, dt = _timed(one, seconds, name=f"vector_env_{num_envs}{'_lean' if infos == 'lean' else ''}_env_steps_per_s")
        return n * num_envs / dt
    finally:
        envs.close()


def measure(address: str, args: argparse.Namespace) -> dict[str, float]:
    """Every figure of the bench against the server at ``address``."""
    n = args.num_envs
    return {
        "env_steps_per_s": bench_env(address, args.seconds, args.level),
        "client_step_per_s": bench_client_step(address, args.seconds, args.level),
        "stream_pipelined_steps_per_s": bench_stream(address, args.seconds, args.level, args.pipeline),
        f"vector_env_{n}_env_steps_per_s": bench_vector(address, args.seconds, args.level, n),
        f"vector_env_{n}_lean_env_steps_per_s": bench_vector(address, args.seconds, args.level, n, "lean"),
    }


def run_layout(layout: str, args: argparse.Namespace) -> dict[str, Any]:
    """The figures of one layout: ``shared`` (client and server free to use every CPU) or
    ``colocated`` (this process, its gRPC threads and a local server all on ``args.cpu``;
    an external server's placement is up to whoever started it)."""
    previous = pin_process({args.cpu}) if layout == "colocated" else None
    CPU_US.clear()
    try:
        with ExitStack() as stack:
            address = args.address
            if address is None:
                server = stack.enter_context(LocalServer())  # inherits this process's CPUs
                address = server.address
            figures: dict[str, Any] = dict(measure(address, args))
        figures["client_cpu_us_per_call"] = dict(CPU_US)
        figures["cpus"] = sorted(process_cpus())
        return figures
    finally:
        if previous is not None:
            pin_process(previous)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--address", help="a running server (default: start a local one)")
    parser.add_argument("--seconds", type=float, default=5.0, help="timed seconds per measurement")
    parser.add_argument("--level", default="D0")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--pipeline", type=int, default=32, help="stream requests in flight")
    parser.add_argument(
        "--layout",
        choices=("shared", "colocated", "both"),
        default=None,
        help="where client and server run: free to use every CPU (shared), both on --cpu (colocated), "
        "or one after the other (both; the default with a local server, shared with --address)",
    )
    parser.add_argument("--cpu", type=int, default=None, help="the CPU of the colocated layout (default: the lowest allowed)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = parser.parse_args(argv)
    layout = args.layout or ("shared" if args.address else "both")
    if args.cpu is None:
        args.cpu = min(process_cpus())
    layouts = ("shared", "colocated") if layout == "both" else (layout,)
    if args.address is not None and "colocated" in layouts:
        print(f"note: only this client is pinned to CPU {args.cpu}; pin the server yourself (taskset -c {args.cpu} ...)", file=sys.stderr)

    results = {name: run_layout(name, args) for name in layouts}
    meta = {
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "server": "(external)" if args.address else str(find_server_binary()),
        "level": args.level,
        "seconds": args.seconds,
        "GRPC_EXPERIMENTS": os.environ.get("GRPC_EXPERIMENTS", ""),
    }
    if args.json:
        print(json.dumps({**meta, "layouts": results}))
        return 0
    print(f"explorer-client bench: {meta}, load average {os.getloadavg()[0]:.2f}")
    targets = {"env_steps_per_s": 5_000, f"vector_env_{args.num_envs}_env_steps_per_s": 100_000}
    for name, figures in results.items():
        where = "client and server free to use every CPU" if name == "shared" else f"client and server on CPU {args.cpu}"
        print(f"layout {name} ({where}; this process on CPUs {figures['cpus']}):")
        for key, value in figures.items():
            if not isinstance(value, float):
                continue
            target = targets.get(key)
            verdict = "" if target is None else f"  (target ≥ {target:,}: {'met' if value >= target else 'NOT met'})"
            cpu = figures["client_cpu_us_per_call"].get(key)
            cpu_text = "" if cpu is None else f"  [client CPU {cpu:,.0f} µs/call]"
            print(f"  {key:<36} {value:>12,.0f}{verdict}{cpu_text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""How work between calls slows the calls: raw StepBatch(64) calls of a 64-env vector env,
each followed either by the env's own decoding of the reply or by a plain Python loop of
about the same length.

    client-py/.venv/bin/python client-py/bench/idle_gap.py target/release/explorer-server
    scripts/keep-cpus-awake.sh client-py/.venv/bin/python client-py/bench/idle_gap.py target/release/explorer-server

Prints per variant the median wall time and the thread's CPU time of the call, and of the
work after it (µs, 2000 calls). On a VM whose idle vCPUs wake slowly, the call is much slower
with a gap than back to back, and keeping the CPUs busy with SCHED_IDLE spinners
(``scripts/keep-cpus-awake.sh``) removes most of the difference.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from explorer_client import ExplorerVectorEnv, LocalServer
from explorer_client._proto import explorer_pb2 as pb


def main(binary: str | None) -> None:
    with LocalServer(binary=binary) as server:
        env = ExplorerVectorEnv(64, "D0", address=server.address, infos="lean")
        try:
            env.reset(seed=0)
            acts = np.random.default_rng(1).uniform(-1, 1, size=(64, 64, 2))
            call = env._step_batch_stream
            requests = []
            for i in range(64):
                request = pb.StepBatchRequest()
                request.CopyFrom(env._request)
                request.actions[:] = acts[i].reshape(-1).tolist()
                requests.append(request)
            clock, cpu = time.perf_counter, time.thread_time
            for variant in ("decode", "python loop", "decode", "python loop"):
                call_wall, call_cpu, after_wall, after_cpu = [], [], [], []
                for i in range(2000):
                    t0, c0 = clock(), cpu()
                    reply = call(requests[i & 63], timeout=30.0)
                    t1, c1 = clock(), cpu()
                    if variant == "decode":
                        env._decoder.decode_columns(reply)
                    else:
                        x = 0
                        for _ in range(1500):
                            x += 1
                    t2, c2 = clock(), cpu()
                    call_wall.append(t1 - t0)
                    call_cpu.append(c1 - c0)
                    after_wall.append(t2 - t1)
                    after_cpu.append(c2 - c1)

                def med(values: list[float]) -> float:
                    return statistics.median(values) * 1e6

                print(
                    f"{variant:12s} call: wall {med(call_wall):5.0f} cpu {med(call_cpu):5.0f} µs | "
                    f"after it: wall {med(after_wall):5.0f} cpu {med(after_cpu):5.0f} µs"
                )
        finally:
            env.close()


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)

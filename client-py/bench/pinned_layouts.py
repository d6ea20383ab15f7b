#!/usr/bin/env python3
"""bench.py's single-env, vector and lean vector figures with client and server pinned by hand
to each of several CPU layouts, one line per layout, for a few rounds.

    client-py/.venv/bin/python client-py/bench/pinned_layouts.py [--rounds 3] [--seconds 2]

The server is a :class:`~explorer_client.LocalServer` with ``cpus=``; the client is bench.py
in a child process with its CPU affinity set before it starts. Linux, 2 CPUs or more.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from explorer_client import LocalServer

BENCH = Path(__file__).with_name("bench.py")
LAYOUTS = (({1}, {0}), ({0}, {0}), ({0, 1}, {0}), ({0}, {0, 1}), ({0, 1}, {0, 1}))


def _cpus(cpus: set[int]) -> str:
    return ",".join(map(str, sorted(cpus)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args()
    for round_ in range(1, args.rounds + 1):
        print(f"round {round_}", flush=True)
        for server_cpus, client_cpus in LAYOUTS:
            with LocalServer(cpus=server_cpus) as server:
                cmd = [sys.executable, str(BENCH), "--address", server.address, "--layout", "shared",
                       "--seconds", str(args.seconds), "--json"]
                out = subprocess.run(
                    cmd, capture_output=True, text=True, check=True,
                    preexec_fn=lambda cpus=client_cpus: os.sched_setaffinity(0, cpus),
                )
            d = json.loads(out.stdout)["layouts"]["shared"]
            print(
                f"  server CPUs {_cpus(server_cpus):>4}  client CPUs {_cpus(client_cpus):>4}  "
                f"single {d['env_steps_per_s']:7.0f}  vector {d['vector_env_64_env_steps_per_s']:8.0f}  "
                f"lean {d['vector_env_64_lean_env_steps_per_s']:8.0f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

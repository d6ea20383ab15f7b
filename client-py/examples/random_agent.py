#!/usr/bin/env python3
"""The paper's benchmark policy: uniform random actions in [-1, 1]², then WR and PMC.

    client-py/.venv/bin/python client-py/examples/random_agent.py --level D0 --episodes 50

Runs on a local server it starts (or ``--address``), one ExplorerEnv, one Step per cycle.
The paper's Table 4 gives WR 2.22 % and PMC 56.54 % for the random policy at D0 over 10 000
episodes; a few dozen episodes only come near that.
"""

from __future__ import annotations

import argparse
import time
from contextlib import ExitStack

import gymnasium as gym

import explorer_client  # noqa: F401  (registers Explorer-D*-v1)
from explorer_client import LocalServer
from metrics import Metrics


def server_address(stack: ExitStack, address: str | None) -> str:
    """``address``, or that of a LocalServer started for the script's lifetime."""
    if address:
        return address
    server = stack.enter_context(LocalServer())
    print(f"started {server.binary} at {server.address}", flush=True)
    return server.address


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--address", help="a running explorer-server (default: start a local one)")
    parser.add_argument("--level", default="D0", choices=["D0", "D1", "D2", "D3"])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    with ExitStack() as stack:
        address = server_address(stack, args.address)
        env = stack.enter_context(gym.make(f"Explorer-{args.level}-v1", address=address))
        env.action_space.seed(args.seed)
        metrics = Metrics()
        steps = 0
        start = time.perf_counter()
        obs, info = env.reset(seed=args.seed)
        while metrics.episodes < args.episodes:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            steps += 1
            if terminated or truncated:
                metrics.add(info)
                obs, info = env.reset()
        elapsed = time.perf_counter() - start
        print(f"random policy, {args.level}: {metrics.line()}")
        print(f"{steps} steps in {elapsed:.1f} s ({steps / elapsed:,.0f} steps/s)")


if __name__ == "__main__":
    main()

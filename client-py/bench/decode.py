#!/usr/bin/env python3
"""Client CPU of decoding one 64-env StepBatch reply, without the call: parsing it into the
generated message (which grpcio does on its own thread), the vector env's ``decode_columns``,
and the masks and the observation copy that ``step`` adds, hot, on a reply taken from a local
server.

    client-py/.venv/bin/python client-py/bench/decode.py [--num-envs 64] [--reps 5000]

Prints the mean µs per decode with full infos and with ``infos="lean"``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from explorer_client import ExplorerVectorEnv, LocalServer
from explorer_client._proto import explorer_pb2 as pb
from explorer_client.vector_env import _masked


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--reps", type=int, default=5000)
    args = parser.parse_args()
    n = args.num_envs
    with LocalServer() as server:
        for infos in ("full", "lean"):
            envs = ExplorerVectorEnv(n, "D0", address=server.address, infos=infos)
            try:
                envs.reset(seed=0)
                actions = np.random.default_rng(0).uniform(-1, 1, size=(n, 2))
                for _ in range(50):
                    envs.step(actions)
                client = envs.client
                envs._request.actions[:] = actions.reshape(-1).tolist()
                data = client._call("StepBatch", envs._step_batch_stream, envs._request, client.timeout).SerializeToString()
                decoder = envs._decoder

                def once() -> None:
                    out = decoder.decode_columns(pb.StepBatchResponse.FromString(data))
                    _masked(out[4], np.ones(n, dtype=np.bool_))
                    out[0].copy()

                for _ in range(args.reps // 5):
                    once()
                start = time.perf_counter()
                for _ in range(args.reps):
                    once()
                print(f"decode {n} rows, infos={infos}: {(time.perf_counter() - start) / args.reps * 1e6:6.1f} µs")
            finally:
                envs.close()


if __name__ == "__main__":
    main()

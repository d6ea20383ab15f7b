#!/usr/bin/env python3
"""A/B of the environments' hot path against grpcio's public API.

    client-py/.venv/bin/python client-py/bench/ab_core_calls.py target/release/explorer-server

One server, two ExplorerEnv and two 64-env ExplorerVectorEnv (infos="lean"). One of each is
made with EXPLORER_CLIENT_CORE_CALLS=1, the default: a lockstep StreamSteps stream on grpcio's
core channel. The other is made with 0: unary calls through grpcio's public multicallable.
They are stepped in alternating windows (25 each), so that both see the same machine load.
Prints the best and median window rate, and the client CPU per call (min and median).
"""
import os
import statistics
import sys
import time

import numpy as np
from explorer_client import ExplorerEnv, ExplorerVectorEnv, LocalServer
from explorer_client._core_calls import CORE_CALLS_ENV

def make(cls, core, *a, **k):
    os.environ[CORE_CALLS_ENV] = "1" if core else "0"
    return cls(*a, **k)

def window(fn, n):
    c = time.process_time(); t = time.perf_counter()
    for i in range(n): fn(i)
    return (time.perf_counter() - t) / n * 1e6, (time.process_time() - c) / n * 1e6

with LocalServer(binary=sys.argv[1]) as s:
    acts = np.random.default_rng(0).uniform(-1, 1, size=(4096, 2)).astype(np.float32)
    res = {}
    envs = {core: make(ExplorerEnv, core, "D0", address=s.address) for core in (True, False)}
    for e in envs.values(): e.reset(seed=0)
    def single(e):
        def f(i):
            _, _, te, tr, _ = e.step(acts[i & 4095])
            if te or tr: e.reset()
        return f
    vacts = np.random.default_rng(1).uniform(-1, 1, size=(64, 64, 2)).astype(np.float32)
    venvs = {core: make(ExplorerVectorEnv, core, 64, "D0", address=s.address, infos="lean") for core in (True, False)}
    for e in venvs.values(): e.reset(seed=0)
    def vec(e):
        return lambda i: e.step(vacts[i & 63])
    for name, fns, n, mult in (("single", {c: single(e) for c, e in envs.items()}, 400, 1), ("vector64-lean", {c: vec(e) for c, e in venvs.items()}, 40, 64)):
        for c, f in fns.items(): window(f, n)
        for rep in range(25):
            for c, f in fns.items():
                res.setdefault((name, c), []).append(window(f, n))
        for c in (True, False):
            w = res[(name, c)]
            walls = sorted(x[0] for x in w); cpus = sorted(x[1] for x in w)
            print(f"{name:14s} core={c!s:5s} best {mult*1e6/walls[0]:8.0f}/s median {mult*1e6/statistics.median(walls):8.0f}/s  client CPU/call min {cpus[0]:6.1f} median {statistics.median(cpus):6.1f} µs")
    for e in list(envs.values()) + list(venvs.values()): e.close()

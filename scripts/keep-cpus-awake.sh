#!/usr/bin/env bash
# Runs a command while one SCHED_IDLE busy loop per CPU keeps the CPUs out of their idle
# states:
#
#   scripts/keep-cpus-awake.sh cargo bench -p explorer-tests --bench grpc
#   scripts/keep-cpus-awake.sh client-py/.venv/bin/python client-py/bench/bench.py
#
# On a virtual machine, a vCPU that goes idle between two calls (the client waiting for the
# server, the server waiting for the next request) is woken through the host, and its caches
# come back cold. On the 2-core development VM that doubled the wall time of a StepBatch(64)
# call from a Python vector env (README, "Benchmarks"). SCHED_IDLE threads run only when
# nothing else wants the CPU, so they take no time from the client or the server, but they
# keep the CPUs busy (and hot) for as long as the command runs. Needs util-linux's chrt.
set -euo pipefail
if [ "$#" -eq 0 ]; then
    echo "usage: scripts/keep-cpus-awake.sh COMMAND [ARGS...]" >&2
    exit 2
fi
command -v chrt >/dev/null || { echo "keep-cpus-awake: needs chrt (util-linux)" >&2; exit 1; }
spinners=()
stop() { kill "${spinners[@]}" 2>/dev/null || true; wait "${spinners[@]}" 2>/dev/null || true; }
trap stop EXIT
for _ in $(seq 1 "$(nproc)"); do
    chrt --idle 0 sh -c 'while :; do :; done' &
    spinners+=("$!")
done
set +e
"$@"
rc=$?
set -e
exit "$rc"

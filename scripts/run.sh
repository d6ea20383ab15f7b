#!/usr/bin/env bash
# The main job, from a fresh clone on a fresh machine: install torch into the project's
# virtual environment, build, start explorer-server, train the agent at D0 for a few minutes
# (MINUTES, default 5), evaluate it and the three baselines on 1000 fixed seeds, and print the
# Table-4-style summary; the curves and tables land in out/agent-d0-tuned/.
set -euo pipefail
cd "$(dirname "$0")/.."
exec agent/scripts/main-job.sh "$@"

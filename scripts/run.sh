#!/usr/bin/env bash
# The main job, from a fresh clone on a fresh machine: build, then the baseline table at D0
# (random, lawnmower and oracle under the paper's rule set).
set -euo pipefail
cd "$(dirname "$0")/.."

cargo build --release -p explorer-server
for policy in random lawnmower oracle; do
  ./target/release/explorer-server baseline --policy "$policy" --level 0 --episodes 2000 --seed 1
  echo
done

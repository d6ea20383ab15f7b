#!/usr/bin/env bash
# The agent's main job: set up torch, build, start explorer-server, train at D0 for a bounded
# few minutes, evaluate the checkpoint and the three baselines on the same 1000 fixed seeds,
# and write the Table-4-style summary and the MAR/BHA curves.
#
#   agent/scripts/main-job.sh                 # 5 minutes of training, tuned preset
#   MINUTES=60 PRESET=paper OUT=out/d0-paper agent/scripts/main-job.sh
#
# Environment: MINUTES (training budget, default 5), PRESET (paper|tuned, default tuned),
# LEVEL (d0..d3, default d0), EPISODES (evaluation episodes, default 1000), SEED (default 1),
# OUT (output directory, default out/agent-<level>-<preset>), PORT (default 50071),
# VALIDATE (minutes of training between validations, default MINUTES/10 but at least 2; 0 =
# none: validations count as training time, and in a 5-minute run every 30 s they took a fifth
# of it on a slow VM),
# NOISE (σ of the noisy evaluation, default 0.05), EXTRA (more `train` flags, e.g.
# "--belief off").
#
# With validation, the agent evaluated is the one selected on the validation seeds
# (RUN/best; with EXTRA="--finalists 3", the winner of a final round among the three best
# validations, on seeds of its own), in both modes: deterministic (trained-<level>) and with σ = NOISE
# (trained-<level>-noisy); without, the last checkpoint.
set -euo pipefail
cd "$(dirname "$0")/../.."

MINUTES="${MINUTES:-5}"
PRESET="${PRESET:-tuned}"
LEVEL="${LEVEL:-d0}"
EPISODES="${EPISODES:-1000}"
SEED="${SEED:-1}"
PORT="${PORT:-50071}"
OUT="${OUT:-out/agent-$LEVEL-$PRESET}"
EXTRA="${EXTRA:-}"
VALIDATE="${VALIDATE:-$(awk "BEGIN { m = $MINUTES / 10; print (m < 2 ? 2 : m) }")}"
NOISE="${NOISE:-0.05}"

scripts/setup-torch.sh
eval "$(scripts/setup-torch.sh --env)"
cargo build --release -p explorer-server -p explorer-agent
BIN="${CARGO_TARGET_DIR:-target}/release"

"$BIN/explorer-server" serve --addr "127.0.0.1:$PORT" &
server=$!
trap 'kill -INT "$server" 2>/dev/null || true; wait "$server" 2>/dev/null || true' EXIT
for _ in $(seq 1 50); do
    (exec 3<>"/dev/tcp/127.0.0.1/$PORT") 2>/dev/null && break
    sleep 0.2
done

mkdir -p "$OUT"
agent=("$BIN/explorer-agent")
server_flag=(--server "127.0.0.1:$PORT" --level "$LEVEL")
# shellcheck disable=SC2086
"${agent[@]}" train "${server_flag[@]}" --preset "$PRESET" --seed "$SEED" \
    --minutes "$MINUTES" --run-dir "$OUT/run" --validate-minutes "$VALIDATE" \
    --validation-noise "$NOISE" $EXTRA
evals=()
for policy in random lawnmower oracle; do
    "${agent[@]}" eval "${server_flag[@]}" --policy "$policy" --episodes "$EPISODES" --out "$OUT/eval"
    evals+=(--eval "$OUT/eval/$policy-$LEVEL.json")
done
checkpoint="$OUT/run"
[[ -d "$OUT/run/best" ]] && checkpoint="$OUT/run/best"
for mode in deterministic noisy; do
    name="trained-$LEVEL" sigma=0
    [[ $mode == noisy ]] && name="trained-$LEVEL-noisy" sigma="$NOISE"
    "${agent[@]}" eval "${server_flag[@]}" --checkpoint "$checkpoint" --name "$name" \
        --noise "$sigma" --episodes "$EPISODES" --out "$OUT/eval"
    evals+=(--eval "$OUT/eval/$name.json")
done
"${agent[@]}" report --run "$OUT/run" "${evals[@]}" --out "$OUT"
cat "$OUT/table4.md"

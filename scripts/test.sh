#!/usr/bin/env bash
# Every test of the project, from a fresh clone on a fresh machine: the README's test command
# and the whole of CI (.ci/run calls this and nothing else).
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n==> %s\n' "$*"; }

step "format"
cargo fmt --all -- --check

step "lint (proto, server, tests)"
cargo clippy --all-targets -- -D warnings

step "Rust tests (proto, server, tests), benches in quick mode"
cargo test --all-targets

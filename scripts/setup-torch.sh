#!/usr/bin/env bash
# Sets up libtorch for the agent (`explorer-agent`, crate agent/): a project virtual
# environment `.venv` at the repository root holding torch==2.13.0 from PyPI, which tch 0.26
# links against through LIBTORCH_USE_PYTORCH=1. Idempotent: a second run that finds the right
# torch does nothing but print the environment to build with.
#
#   scripts/setup-torch.sh            # create .venv if missing, install torch if missing
#   eval "$(scripts/setup-torch.sh --env)"   # export the build environment into this shell
#
# Then build and test the agent:
#   cargo build --release -p explorer-agent       # target/release/explorer-agent
#   cargo test -p explorer-agent
# agent/build.rs gives the binary an rpath to torch's lib dir, so it runs without
# LD_LIBRARY_PATH.
set -euo pipefail

TORCH_VERSION="2.13.0"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${EXPLORER_VENV:-$ROOT/.venv}"
PYTHON="${PYTHON:-python3}"

print_env() {
    echo "export VIRTUAL_ENV=\"$VENV\""
    echo "export PATH=\"$VENV/bin:\$PATH\""
    echo "export LIBTORCH_USE_PYTORCH=1"
    # tch refuses a libtorch other than the one it was generated for unless told; 0.26 is
    # generated for 2.13, so no bypass is needed or set. The agent builds in the workspace's
    # own target dir: the rpath comes from agent/build.rs, not RUSTFLAGS, so nothing the
    # server's build made is rebuilt, and the shared dependencies are built once.
}

if [[ "${1:-}" == "--env" ]]; then
    print_env
    exit 0
fi

if [[ ! -x "$VENV/bin/python" ]]; then
    echo "setup-torch: creating $VENV" >&2
    "$PYTHON" -m venv "$VENV"
fi

installed="$("$VENV/bin/python" -c 'import torch; print(torch.__version__)' 2>/dev/null || true)"
# PyPI's Linux wheel reports e.g. "2.13.0+cu128"; compare the release part only.
if [[ "${installed%%+*}" != "$TORCH_VERSION" ]]; then
    # The wheels (torch and its CUDA libraries) are ~3 GB to download and ~5 GB installed.
    # Say so before pip runs out of disk half-way, and keep no second copy in pip's cache.
    need_mb="${EXPLORER_TORCH_DISK_MB:-9000}"
    free_mb="$(df -Pm "$(dirname "$VENV")" | awk 'NR == 2 { print $4 }')"
    if [[ -n "$free_mb" && "$free_mb" -lt "$need_mb" ]]; then
        echo "setup-torch: installing torch==$TORCH_VERSION needs about $need_mb MB free on" \
            "$(dirname "$VENV") (download and install); $free_mb MB are free." \
            "Free some space (cargo clean, ~/.cache/pip) or set EXPLORER_TORCH_DISK_MB." >&2
        exit 1
    fi
    echo "setup-torch: installing torch==$TORCH_VERSION (found: ${installed:-none}; $free_mb MB free)" >&2
    "$VENV/bin/python" -m pip install --disable-pip-version-check --no-cache-dir --quiet \
        "torch==$TORCH_VERSION"
else
    echo "setup-torch: torch $installed already in $VENV" >&2
fi

libdir="$("$VENV/bin/python" -c 'import os, torch; print(os.path.join(os.path.dirname(torch.__file__), "lib"))')"
if [[ ! -e "$libdir/libtorch_cpu.so" ]]; then
    echo "setup-torch: $libdir/libtorch_cpu.so is missing: the torch install is broken" >&2
    exit 1
fi
echo "setup-torch: libtorch at $libdir" >&2
echo "setup-torch: build environment (eval \"\$(scripts/setup-torch.sh --env)\"):" >&2
print_env >&2

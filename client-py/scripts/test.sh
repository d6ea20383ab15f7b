#!/usr/bin/env bash
# Runs the client-py test suite against a real explorer-server.
#
#   client-py/scripts/test.sh [pytest args...]
#
# Creates client-py/.venv if it is missing (any Python >= 3.10 as $PYTHON, default python3),
# installs the package with its test extras, and runs pytest. It builds no Rust: the server
# binary comes from $EXPLORER_SERVER_BIN, else `explorer-server` on PATH, else the repository's
# target/release or target/debug (`cargo build --release -p explorer-server`).
# Exits non-zero on any failure, including pytest's "no tests collected" (exit 5).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$here/.venv"
python="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    echo "client-py: creating $venv" >&2
    "$python" -m venv "$venv"
fi
# Reinstall only when pyproject.toml changed since the last install.
stamp="$venv/.explorer-client-installed"
if [ ! -f "$stamp" ] || [ "$here/pyproject.toml" -nt "$stamp" ]; then
    "$venv/bin/python" -m pip install --quiet --no-cache-dir --upgrade pip
    "$venv/bin/python" -m pip install --quiet --no-cache-dir -e "$here[test]"
    touch "$stamp"
fi

cd "$here"
# Fail early, with the fix, if there is no server binary to test against.
"$venv/bin/python" -c 'from explorer_client import find_server_binary; print("client-py: server binary", find_server_binary())'

set +e
"$venv/bin/python" -m pytest "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
    echo "client-py: pytest collected no tests; counting that as a failure" >&2
    exit 1
fi
exit "$rc"

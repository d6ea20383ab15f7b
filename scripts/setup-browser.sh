#!/usr/bin/env sh
# Installs headless Chromium (Debian's `chromium` package) for the web view's browser test
# (tests/tests/web.rs). Idempotent: does nothing when /usr/bin/chromium is already there.
# Needs root (or sudo) for apt-get.
set -eu

if [ -x /usr/bin/chromium ]; then
    echo "chromium present: $(/usr/bin/chromium --version 2>/dev/null || echo /usr/bin/chromium)"
    exit 0
fi

if [ "$(id -u)" -ne 0 ]; then
    SUDO=sudo
else
    SUDO=
fi
$SUDO apt-get update
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y chromium
echo "chromium installed: $(/usr/bin/chromium --version 2>/dev/null || echo /usr/bin/chromium)"

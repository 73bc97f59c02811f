#!/usr/bin/env bash
# Install headless Chromium (Debian package `chromium`) for the Meshcat replay
# test (tests/test_replay_browser.py). Idempotent: does nothing when
# /usr/bin/chromium exists. Needs root for apt-get; exits 1 otherwise.
set -euo pipefail
if [ -x /usr/bin/chromium ]; then
    exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
    echo "install_chromium.sh: /usr/bin/chromium is missing and installing it needs root" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update
apt-get install -y chromium
test -x /usr/bin/chromium

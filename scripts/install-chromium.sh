#!/usr/bin/env bash
# Install Debian's Chromium for the live map's browser test (tests/web.rs),
# if it is not there. Used by .ci/run, and by the test itself on a machine
# without it. Needs root or sudo.
set -euo pipefail
if command -v chromium >/dev/null 2>&1; then exit 0; fi
sudo=""; [ "$(id -u)" -eq 0 ] || sudo=sudo
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq chromium >/dev/null
command -v chromium

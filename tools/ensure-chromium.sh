#!/usr/bin/env bash
# Installs Debian's chromium for the browser tests when it is missing (needs root and apt).
# The browser tests use /usr/bin/chromium through playwright's executable_path: no browser download.
set -euo pipefail
if [ -x /usr/bin/chromium ]; then exit 0; fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    echo "ensure-chromium: /usr/bin/chromium is missing and cannot be installed here (need root and apt-get);" >&2
    echo "ensure-chromium: install Debian's 'chromium' package, or the browser tests will fail." >&2
    exit 1
fi
echo "ensure-chromium: installing Debian's chromium (apt-get) for the browser tests"
export DEBIAN_FRONTEND=noninteractive
apt-get update -q >/dev/null
apt-get install -y -q chromium >/dev/null

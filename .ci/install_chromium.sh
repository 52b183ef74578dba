#!/usr/bin/env bash
# Install Debian's chromium and chromium-driver for the headless-browser test of the viewer page
# (tests/test_viewer.py). Does nothing (exit 0) when both are already there; when apt-get is
# missing or the user can neither run it as root nor through sudo, it says why and exits 0, and
# the browser tests then skip with "chromium not found: ...".
set -u

have() { command -v "$1" >/dev/null 2>&1; }

if have chromium && { have chromedriver || [ -x /usr/lib/chromium/chromedriver ]; }; then
    echo "install_chromium: chromium and chromedriver are already installed"
    exit 0
fi
if ! have apt-get; then
    echo "install_chromium: apt-get not found; install chromium and chromedriver yourself (the viewer's browser tests skip without them)"
    exit 0
fi
if [ "$(id -u)" -eq 0 ]; then
    SUDO=""
elif have sudo && sudo -n true 2>/dev/null; then
    SUDO="sudo -n"
else
    echo "install_chromium: not root and no password-less sudo; cannot run apt-get (the viewer's browser tests will skip)"
    exit 0
fi

export DEBIAN_FRONTEND=noninteractive
if ! $SUDO apt-get install -y --no-install-recommends chromium chromium-driver; then
    echo "install_chromium: first try failed; updating the package lists and trying again"
    if ! { $SUDO apt-get update && $SUDO apt-get install -y --no-install-recommends chromium chromium-driver; }; then
        echo "install_chromium: apt-get could not install chromium chromium-driver (the viewer's browser tests will skip)"
        exit 0
    fi
fi
chromium --version 2>/dev/null || true
exit 0

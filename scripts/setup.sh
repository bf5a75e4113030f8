#!/usr/bin/env bash
# Sets up drake_hiergrasp on a fresh Debian/Ubuntu machine: system packages, a virtual
# environment in .venv, and the package (editable) with its test extras. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."

# System libraries: open3d needs libusb and libgomp; Drake's VTK renderer uses EGL/GL;
# chromium (headless) lets the tests open a meshcat recording in a real browser.
missing=()
for pkg in libusb-1.0-0 libgomp1 libegl1 libgl1 libglib2.0-0 chromium; do
  dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "installing system packages: ${missing[*]}"
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q "${missing[@]}"
fi

PYTHON="${PYTHON:-python3.11}"
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
"$PYTHON" -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 is required (drake 1.51.1 wheels)"'
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
.venv/bin/python -m pip install -q -e '.[test]'
echo "drake_hiergrasp is installed in $(pwd)/.venv"

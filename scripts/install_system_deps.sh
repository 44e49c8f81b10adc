#!/usr/bin/env bash
# System libraries the Python wheels need: open3d links libusb; jemalloc makes CPU training and
# workers ~2.5x faster (see docs/training.md). Installed only when missing, only when we can.
set -euo pipefail
need=()
ldconfig -p | grep -q 'libusb-1.0.so.0' || need+=(libusb-1.0-0)
ldconfig -p | grep -q 'libjemalloc.so.2' || need+=(libjemalloc2)
# the web page's browser test drives Debian's Chromium (Playwright's own browser downloads do not work here)
command -v chromium >/dev/null || need+=(chromium)
# the export tests run the Khronos glTF-Validator (an npm package) under Node.js
command -v npm >/dev/null || need+=(nodejs npm)
if [ ${#need[@]} -eq 0 ]; then exit 0; fi
if [ "$(id -u)" -ne 0 ] && ! command -v sudo >/dev/null; then
  echo "missing system packages: ${need[*]} (install them with your package manager)" >&2
  exit 1
fi
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO=sudo
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get install -y -q "${need[@]}" >/dev/null 2>&1 || { $SUDO apt-get update -q >/dev/null && $SUDO apt-get install -y -q "${need[@]}" >/dev/null; }

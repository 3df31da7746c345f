#!/usr/bin/env bash
# Debian packages for headless runs: MuJoCo renders through EGL on Mesa's llvmpipe (libegl1,
# libgl1, libgles2) or OSMesa (libosmesa6); Chromium opens the leaderboard's HTML page in a
# test. Videos need no package (imageio-ffmpeg ships its binary). Without root or apt-get this
# prints what to install and exits 0.
set -euo pipefail
PACKAGES=(libegl1 libgl1 libgles2 libosmesa6 libglib2.0-0 chromium chromium-driver)
if ! command -v apt-get >/dev/null; then
  echo "install-system-deps: no apt-get; make sure these are installed: ${PACKAGES[*]}"; exit 0
fi
if [ "$(id -u)" != 0 ]; then
  echo "install-system-deps: not root; run: sudo apt-get install -y ${PACKAGES[*]}"; exit 0
fi
missing=()
for p in "${PACKAGES[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
echo "install-system-deps: ok"

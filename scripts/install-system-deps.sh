#!/usr/bin/env bash
# Debian packages for headless rendering: MuJoCo via EGL on Mesa's llvmpipe (libegl1,
# libgl1, libgles2), OSMesa as a fallback (libosmesa6), ffmpeg-free video through
# imageio-ffmpeg's own binary; Chromium opens the leaderboard HTML page in a test. Skipped when not root or without apt-get (install them yourself).
set -euo pipefail
PACKAGES=(libegl1 libgl1 libgles2 libosmesa6 libglib2.0-0 chromium)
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

#!/usr/bin/env bash
# Install everything MemoryTalker Studio needs on a fresh Debian 12 machine (run as root or with sudo).
# Creates the virtual environment .venv in the repository root and installs the project into it.
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
APT_PACKAGES="python3-venv xvfb xauth libgl1 libglx-mesa0 libgl1-mesa-dri libegl1 libxkbcommon0 \
 libxkbcommon-x11-0 libxcb-cursor0 libxcb-icccm4 libxcb-image0 libxcb-keysyms1 libxcb-render-util0 \
 libxcb-render0 libxcb-shape0 libxcb-util1 libxcb-xkb1 libglib2.0-0 libfontconfig1 fonts-dejavu-core \
 libdbus-1-3 libportaudio2 libsndfile1 espeak-ng flite ffmpeg \
 festival festvox-kallpc16k festvox-kdlpc16k festvox-us-slt-hts"
missing=""
for p in $APT_PACKAGES; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  # shellcheck disable=SC2086
  $SUDO apt-get install -y -qq --no-install-recommends $missing
fi
PY="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# torch is pinned: an unpinned torch pulls a multi-GB CUDA build.
.venv/bin/python -m pip install -q torch==2.13.0
.venv/bin/python -m pip install -q -e ".[dev]"
# The Khronos glTF validator (npm gltf-validator, plain JavaScript), run by tests/test_gltf.py;
# where npm is missing or the registry cannot be reached, that one test is skipped.
if command -v npm >/dev/null 2>&1; then
  npm install --silent --no-audit --no-fund --prefix .venv/gltf-validator gltf-validator@2.0.0-dev.3.10 \
    >/dev/null 2>&1 || echo "note: the glTF validator (npm gltf-validator) did not install; its test is skipped"
fi
echo "installed: $(.venv/bin/memorytalker --version)"

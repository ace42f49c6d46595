#!/usr/bin/env bash
# Installs everything a fresh Debian machine lacks: the GL libraries for headless MuJoCo
# rendering (EGL, with OSMesa as the fallback), the CPU build of PyTorch and this project.
#   bash scripts/install.sh          # runtime, the web app included (fastapi, uvicorn)
#   bash scripts/install.sh --dev    # plus the test tools, Ray (the [cluster] extra) and Debian's chromium
set -euo pipefail
cd "$(dirname "$0")/.."

debs=(libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libosmesa6)
# Browser tests drive Debian's chromium with Playwright: no browser download works here.
[ "${1:-}" = "--dev" ] && debs+=(chromium)
missing=()
for p in "${debs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi

# The CPU wheel first: an unpinned torch would pull a multi-GB CUDA build.
python -m pip install -q --disable-pip-version-check "torch==2.13.0"
extra="[app]"
[ "${1:-}" = "--dev" ] && extra="[dev,app,cluster]"
python -m pip install -q --disable-pip-version-check -e ".${extra}"

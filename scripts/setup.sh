#!/usr/bin/env bash
# Install the system packages geowind builds against (Debian/Ubuntu): Ipopt with its C
# interface, found through pkg-config. Does nothing when they are already there.
set -euo pipefail
if command -v pkg-config >/dev/null 2>&1 && pkg-config --exists ipopt; then
  exit 0
fi
pkgs=(coinor-libipopt-dev pkg-config)
if [ "$(id -u)" -eq 0 ]; then
  sudo=()
elif command -v sudo >/dev/null 2>&1; then
  sudo=(sudo)
else
  echo "geowind needs: ${pkgs[*]}; run as root: apt-get install -y ${pkgs[*]}" >&2
  exit 1
fi
echo "installing ${pkgs[*]} ..." >&2
export DEBIAN_FRONTEND=noninteractive
"${sudo[@]}" apt-get update -qq
"${sudo[@]}" apt-get install -y -qq "${pkgs[@]}" >/dev/null

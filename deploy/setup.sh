#!/usr/bin/env bash
# Installs the system packages pipesnake builds against (gilrs needs libudev and pkg-config) on
# Debian/Ubuntu, only when they are missing. Safe to run again.
set -euo pipefail
need=()
for pkg in libudev-dev pkg-config; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  echo "installing ${need[*]}"
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need[@]}"
fi

#!/usr/bin/env bash
# Installs what pipesnake needs, only when missing; safe to run again: Debian packages (gilrs
# needs libudev and pkg-config; `pipesnake plot` draws its text with DejaVu Sans). With --test,
# also what the test suite drives: Debian's Chromium (the view's browser test) and Python's
# `mcap` (the official MCAP reader the end-to-end tests check logs with) and systemd (its
# `systemd-analyze` checks the shipped units).
set -euo pipefail
packages=(libudev-dev pkg-config fonts-dejavu-core)
[ "${1:-}" = "--test" ] && packages+=(chromium systemd)
need=()
for pkg in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  echo "installing ${need[*]}"
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need[@]}"
fi
if [ "${1:-}" = "--test" ] && ! python3 -c "import mcap" 2>/dev/null; then
  echo "installing Python's mcap reader (for the tests)"
  # A Debian-managed python3 refuses plain pip installs (PEP 668); the reader is test-only.
  python3 -m pip install --quiet --disable-pip-version-check mcap ||
    python3 -m pip install --quiet --disable-pip-version-check --break-system-packages mcap
fi

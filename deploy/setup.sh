#!/usr/bin/env bash
# Installs what pipesnake needs, only when missing; safe to run again: Debian packages (gilrs
# needs libudev and pkg-config; `pipesnake plot` draws its text with DejaVu Sans). With --test,
# also what the test suite drives: Debian's Chromium (the view's browser test) and Python's
# `mcap` (the official MCAP reader the end-to-end tests check logs with) and systemd (its
# `systemd-analyze` checks the shipped units). Always: MuJoCo 3.17.0 for the physics plant, its
# shared library and headers taken from the official PyPI wheel (a registry package; Debian's
# libmujoco is 2.2, too old) into .deps/mujoco/, which .cargo/config.toml points the build at.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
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
if [ "${1:-}" = "--test" ] && ! python3 -c "import mcap, google.protobuf, websockets" 2>/dev/null; then
  echo "installing Python's mcap reader, protobuf and websockets (for the tests)"
  # A Debian-managed python3 refuses plain pip installs (PEP 668); these are test-only: the
  # official MCAP reader, protobuf to decode the Foxglove channels by the schemas in the log,
  # and a WebSocket client for the live Foxglove server.
  python3 -m pip install --quiet --disable-pip-version-check mcap protobuf websockets ||
    python3 -m pip install --quiet --disable-pip-version-check --break-system-packages mcap protobuf websockets
fi

mujoco_version=3.17.0
mujoco_sha256=d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874
mujoco_dir="$root/.deps/mujoco"
if [ ! -f "$mujoco_dir/lib/libmujoco.so.$mujoco_version" ]; then
  echo "fetching MuJoCo $mujoco_version (the PyPI wheel) into $mujoco_dir"
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
    --python-version 3.11 --platform manylinux_2_28_x86_64 -d "$tmp" "mujoco==$mujoco_version"
  wheel="$(ls "$tmp"/mujoco-"$mujoco_version"-*.whl)"
  echo "$mujoco_sha256  $wheel" | sha256sum --check --quiet ||
    { echo "error: $wheel does not have the expected sha256 $mujoco_sha256" >&2; exit 1; }
  rm -rf "$mujoco_dir.part" && mkdir -p "$mujoco_dir.part/lib"
  python3 - "$wheel" "$mujoco_dir.part" "$mujoco_version" <<'PY'
import sys, zipfile, os
wheel, out, version = sys.argv[1:]
with zipfile.ZipFile(wheel) as z:
    for name in z.namelist():
        if name == f"mujoco/libmujoco.so.{version}":
            with z.open(name) as src, open(os.path.join(out, "lib", os.path.basename(name)), "wb") as dst:
                dst.write(src.read())
        elif name.startswith("mujoco/include/"):
            z.extract(name, out)
PY
  mv "$mujoco_dir.part/mujoco/include" "$mujoco_dir.part/include" && rmdir "$mujoco_dir.part/mujoco"
  ln -sf "libmujoco.so.$mujoco_version" "$mujoco_dir.part/lib/libmujoco.so"
  rm -rf "$mujoco_dir" && mv "$mujoco_dir.part" "$mujoco_dir"
fi

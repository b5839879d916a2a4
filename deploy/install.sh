#!/usr/bin/env bash
# Installs pipesnake under systemd: binaries to $PREFIX/bin (/usr/local/bin), MuJoCo's library
# to $PREFIX/lib/pipesnake, config to
# /etc/pipesnake, units and their shared sandboxing drop-in to /etc/systemd/system, and the
# `pipesnake` system user the units run as. Run from the repository after
# `cargo build --release --workspace`.
# Then: systemctl enable --now pipesnake.target   (simulator), or swap in the servo-driver with
#       systemctl disable --now pipesnake-simulator && systemctl enable --now pipesnake-servo-driver
#       and, to look at it live in Foxglove: systemctl enable --now pipesnake-foxglove
#       and, to drive it from an operator's station: systemctl enable --now pipesnake-link
# DESTDIR=dir installs /etc under dir and creates no user (packaging, and the tests, which then
# check the installed units with systemd-analyze).
set -euo pipefail
cd "$(dirname "$0")/.."
prefix=${PREFIX:-/usr/local}
root=${DESTDIR:-}
units="$root/etc/systemd/system"
install -d "$prefix/bin" "$prefix/lib/pipesnake" "$root/etc/pipesnake/scenarios" "$units/pipesnake-.service.d"
if [ -z "$root" ]; then
  # The units' user: in dialout for the serial port, in input for the gamepad.
  getent group pipesnake >/dev/null || groupadd --system pipesnake
  groups=dialout
  getent group input >/dev/null && groups=dialout,input
  id -u pipesnake >/dev/null 2>&1 ||
    useradd --system --gid pipesnake --groups "$groups" --home-dir /var/lib/pipesnake \
      --no-create-home --shell /usr/sbin/nologin pipesnake
fi
for b in pipesnake pipesnake-input pipesnake-planner pipesnake-kinematics pipesnake-simulator pipesnake-servo-driver pipesnake-logger pipesnake-foxglove pipesnake-link; do
  install -m 0755 "target/release/$b" "$prefix/bin/$b"
done
# MuJoCo for the physics plant, where the binaries' rpath looks for it ($ORIGIN/../lib/pipesnake).
install -m 0644 .deps/mujoco/lib/libmujoco.so.3.17.0 "$prefix/lib/pipesnake/"
ln -sf libmujoco.so.3.17.0 "$prefix/lib/pipesnake/libmujoco.so"
[ -e "$root/etc/pipesnake/stack.toml" ] || install -m 0644 deploy/stack.toml "$root/etc/pipesnake/stack.toml"
install -m 0644 deploy/scenarios/*.toml "$root/etc/pipesnake/scenarios/"
printf 'PIPESNAKE_CONFIG=/etc/pipesnake/stack.toml\n' > "$root/etc/pipesnake/env"
# The units name their programs by absolute path (systemd expands no variables there); another
# prefix is written into the installed copies.
for u in deploy/systemd/*.service deploy/systemd/pipesnake.target; do
  sed "s|^ExecStart=/usr/local/bin/|ExecStart=$prefix/bin/|" "$u" > "$units/$(basename "$u")"
  chmod 0644 "$units/$(basename "$u")"
done
install -m 0644 deploy/systemd/pipesnake-.service.d/*.conf "$units/pipesnake-.service.d/"
if [ -z "$root" ] && command -v systemctl >/dev/null; then systemctl daemon-reload || true; fi
echo "installed; start with: systemctl enable --now pipesnake.target"

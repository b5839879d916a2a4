#!/usr/bin/env bash
# Installs pipesnake under systemd: binaries to /usr/local/bin, config to /etc/pipesnake,
# units to /etc/systemd/system. Run from the repository after `cargo build --release --workspace`.
# Then: systemctl enable --now pipesnake.target   (simulator), or swap in the servo-driver with
#       systemctl disable --now pipesnake-simulator && systemctl enable --now pipesnake-servo-driver
set -euo pipefail
cd "$(dirname "$0")/.."
prefix=${PREFIX:-/usr/local}
install -d "$prefix/bin" /etc/pipesnake /etc/pipesnake/scenarios /etc/systemd/system
for b in pipesnake pipesnake-input pipesnake-planner pipesnake-kinematics pipesnake-simulator pipesnake-servo-driver pipesnake-logger; do
  install -m 0755 "target/release/$b" "$prefix/bin/$b"
done
[ -e /etc/pipesnake/stack.toml ] || install -m 0644 deploy/stack.toml /etc/pipesnake/stack.toml
install -m 0644 deploy/scenarios/*.toml /etc/pipesnake/scenarios/
printf 'PIPESNAKE_CONFIG=/etc/pipesnake/stack.toml\n' > /etc/pipesnake/env
# The units name their programs by absolute path (systemd expands no variables there); another
# prefix is written into the installed copies.
for u in deploy/systemd/*.service deploy/systemd/pipesnake.target; do
  sed "s|^ExecStart=/usr/local/bin/|ExecStart=$prefix/bin/|" "$u" > "/etc/systemd/system/$(basename "$u")"
  chmod 0644 "/etc/systemd/system/$(basename "$u")"
done
command -v systemctl >/dev/null && systemctl daemon-reload || true
echo "installed; start with: systemctl enable --now pipesnake.target"

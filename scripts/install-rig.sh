#!/usr/bin/env bash
# Installs driveline-hil on a rig: binary, configs, DBC, systemd units, networkd
# files and the service user. Run as root from a checkout:
#
#   sudo ./scripts/install-rig.sh [--prefix /usr/local] [--no-build] [--binary PATH]
#
# --binary installs that driveline binary (absolute, or relative to the
# checkout) instead of the one cargo builds, and implies --no-build: the
# systemd test in a VM (tests/systemd_vm.rs) installs the binary under test.
#
# See docs/rig.md for what goes where and how to enable the units.
set -euo pipefail
cd "$(dirname "$0")/.."
prefix=/usr/local
build=1
# Where cargo puts the binary, CARGO_TARGET_DIR included.
binary=${CARGO_TARGET_DIR:-target}/release/driveline
while [ $# -gt 0 ]; do
    case "$1" in
        --prefix) prefix=$2; shift 2 ;;
        --no-build) build=0; shift ;;
        --binary) binary=$2; build=0; shift 2 ;;
        *) echo "usage: $0 [--prefix DIR] [--no-build] [--binary PATH]" >&2; exit 2 ;;
    esac
done
[ "$(id -u)" = 0 ] || { echo "install-rig.sh: run as root" >&2; exit 1; }

[ "$build" = 1 ] && cargo build --release --locked
install -D -m 0755 "$binary" "$prefix/bin/driveline"

# Configs: the tree under /etc/driveline-hil, plus one file per instance name.
install -d -m 0755 /etc/driveline-hil
cp -r hil-configs/paper hil-configs/bench /etc/driveline-hil/
for inst in vcan rig; do
    f=/etc/driveline-hil/$inst.toml
    [ -e "$f" ] && continue   # never overwrite a rig's own config
    case $inst in
        vcan) printf 'extends = "bench/vcan.toml"\nname = "vcan"\n' > "$f" ;;
        rig) printf '# The rig: the paper vehicle on can0. Edit to taste.\nextends = "paper/baseline.toml"\nname = "rig"\n\n[node]\ninstance = "rig"\ncan = "can0"\n' > "$f" ;;
    esac
done
install -D -m 0644 dbc/driveline-hil.dbc "$prefix/share/driveline-hil/dbc/driveline-hil.dbc"
install -D -m 0644 docs/rig.md "$prefix/share/doc/driveline-hil/rig.md"

# The service user, units and CAN interfaces.
install -D -m 0644 systemd/driveline-hil.sysusers /usr/lib/sysusers.d/driveline-hil.conf
systemd-sysusers /usr/lib/sysusers.d/driveline-hil.conf
# /dev/cpu_dma_latency for the driveline group; applied now where udev runs,
# at every boot anyway.
install -D -m 0644 systemd/60-driveline-hil.rules /etc/udev/rules.d/60-driveline-hil.rules
if udevadm control --reload-rules 2>/dev/null; then
    udevadm trigger --settle --action=change --name-match=cpu_dma_latency
fi
for unit in driveline-hil@.service driveline-logger@.service; do
    sed "s#/usr/local/bin/driveline#$prefix/bin/driveline#" "systemd/$unit" > "/etc/systemd/system/$unit"
done
install -d -m 0755 /etc/systemd/network
install -m 0644 systemd/80-vcan0.netdev systemd/80-vcan0.network systemd/80-can0.network /etc/systemd/network/
systemctl daemon-reload 2>/dev/null || echo "install-rig.sh: systemd is not running here; run systemctl daemon-reload on the rig"
echo "installed. Next: systemctl enable --now systemd-networkd driveline-hil@rig.service (see docs/rig.md)"

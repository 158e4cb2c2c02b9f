#!/bin/bash
# Runs in a vcan guest booted with run-in-vm.sh --systemd, chrooted into its
# overlay root (the host's / read-only below a tmpfs), just before the
# initramfs hands PID 1 to systemd. It makes systemd's boot target the
# command: vcan-vm.target wants vcan-vm-command.service, which runs
# guest-run.sh (the same script as without systemd) and then powers the
# guest off, whether the command passed or not.
#
# The boot is kept short and free of side effects: the target pulls only
# sysinit.target and basic.target (journald, udev, tmpfiles, sysusers...),
# and the host's timers (apt-daily and the like) and extra sysinit units are
# masked on the kernel command line by run-in-vm.sh.
set -euo pipefail
units=/etc/systemd/system

# The host is a container (/.dockerenv), and the overlay shows its files: a
# systemd that sees it thinks it runs in a container, ignores the kernel
# command line (the boot target, the masks) and skips units meant for real
# machines. This is a VM.
rm -f /.dockerenv /run/.containerenv

# Left alone, systemd-tmpfiles would empty the host's /tmp at boot (tmp.conf:
# "D /tmp"), file by file through the overlay and 9p: minutes for a few GB,
# and the command may live under /tmp. Masked for this guest.
mkdir -p /etc/tmpfiles.d
ln -sf /dev/null /etc/tmpfiles.d/tmp.conf

cat >"$units/vcan-vm.target" <<'UNIT'
[Unit]
Description=vcan-vm: run the command under systemd
Wants=vcan-vm-command.service
AllowIsolate=yes
UNIT

cat >"$units/vcan-vm-command.service" <<'UNIT'
[Unit]
Description=vcan-vm: the command given to run-in-vm.sh
# Default dependencies: after sysinit.target and basic.target, like any
# service on a booted system.
# guest-run.sh leaves the command's status in the run share and syncs;
# then nothing else is wanted from this guest: power off at once.
SuccessAction=poweroff-immediate
FailureAction=poweroff-immediate
[Service]
Type=oneshot
Environment=VCAN_VM_SYSTEMD=1
ExecStart=/bin/bash /run/vcan-vm/io/guest-run.sh
TimeoutStartSec=infinity
UNIT

# The host's own enabled units (getty, postgresql, ...) are not started: the
# boot target is vcan-vm.target, which wants none of them.

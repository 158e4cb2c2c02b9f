#!/bin/bash
# Runs inside the vcan guest, chrooted into the host's / (read-only 9p), as
# the last step of the initramfs's init; or, with run-in-vm.sh --systemd, as
# vcan-vm-command.service under systemd (VCAN_VM_SYSTEMD=1; the root is then
# a writable overlay and the interfaces are left to the command, which may
# have systemd-networkd make them). run-in-vm.sh copies it to the run
# share, /run/vcan-vm/io, beside what describes the command:
#   argv   the command and its arguments, NUL-separated
#   env    the environment to run it in, NUL-separated NAME=VALUE
#   cwd    the working directory
#   cache  files to copy into the guest's RAM first, NUL-separated (--cache)
# and it leaves there:
#   started  guest uptime when the command started (its mtime is host time)
#   rc       the command's exit status
# The command's stdout and stderr go to the second serial port, which
# run-in-vm.sh connects to its own stdout; the first one (kernel console) goes
# to a log file that run-in-vm.sh shows only when something went wrong.
set -uo pipefail
io=/run/vcan-vm/io
out=/dev/ttyS1

# A raw line: no "\n" -> "\r\n" translation, no echo of anything.
stty -F "$out" raw -echo 2>/dev/null
exec >"$out" 2>&1 </dev/null

note() { echo "vcan-vm guest: $*"; }
die() { note "$*"; echo 125 >"$io/rc"; sync; exit 125; }

note "guest-run.sh starts at uptime $(cut -d" " -f1 /proc/uptime) s"
cwd=$(cat "$io/cwd")

# Writable scratch space: the host's / is read-only here. /tmp is left as the
# host's when the command works under it (a tmpfs would hide its files).
# Under systemd the overlay root is writable already.
systemd=${VCAN_VM_SYSTEMD:-}
if [[ -z $systemd ]]; then
    case "$cwd/" in
        /tmp/*) note "working directory is under /tmp: /tmp stays read-only" ;;
        *) mount -t tmpfs -o mode=1777 tmp /tmp ;;
    esac

    # The CAN interfaces every test may rely on.
    for i in vcan0 vcan1; do
        ip link add dev "$i" type vcan || die "ip link add $i type vcan failed"
        ip link set dev "$i" up || die "ip link set $i up failed"
    done
fi

mapfile -d '' -t argv <"$io/argv"
mapfile -d '' -t env <"$io/env"
mapfile -d '' -t cache <"$io/cache"
((${#argv[@]})) || die "no command given"

# Copy the listed files into RAM and bind them over their own paths: same
# names, no 9p round trips. (With the default cache=loose the guest's page
# cache already does this for whatever is read twice, and copying a test
# binary costs more than running it from 9p: 0.3 s to copy 8 MB against
# 0.2-0.3 s for a first run; so nothing is copied unless asked for.)
mkdir -p /run/vcan-vm/cache
n=0
for f in "${cache[@]}"; do
    [[ $f == /* ]] || f=$cwd/$f
    [[ -f $f ]] || { note "not cached (no such file): $f"; continue; }
    n=$((n + 1))
    cp "$f" "/run/vcan-vm/cache/$n" && mount --bind "/run/vcan-vm/cache/$n" "$f" \
        || die "cannot cache $f"
done

note "ready for the command at uptime $(cut -d" " -f1 /proc/uptime) s${systemd:+ (systemd is PID 1)}"
cd "$cwd" || die "no such directory in the guest: $cwd"
cut -d' ' -f1 /proc/uptime >"$io/started"
note "command starts $(cat "$io/started") s after kernel start: ${argv[*]}"
# Through a pipe, so the command's stdout is no terminal (no colours, no
# terminal line discipline) just as under CI.
env -i "${env[@]}" VCAN_VM_GUEST=1 ${systemd:+VCAN_VM_SYSTEMD=1} "${argv[@]}" 2>&1 | cat
rc=${PIPESTATUS[0]}
echo "$rc" >"$io/rc"
sync
exit 0

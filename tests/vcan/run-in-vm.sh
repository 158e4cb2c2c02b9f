#!/usr/bin/env bash
# Runs a command inside a throwaway QEMU guest whose kernel has SocketCAN,
# with vcan0 and vcan1 up, and exits with the command's exit status.
#
#   tests/vcan/run-in-vm.sh [--timeout SECS] [--cache FILE]... [--systemd] [--] CMD [ARG...]
#
# The guest (Debian's own kernel under TCG; see docs/vcan.md)
# chroots into the host's / shared read-only over 9p, so CMD sees the same
# files, in the same working directory, with this script's environment plus
# VCAN_VM_GUEST=1. /tmp, /run and /dev/shm are fresh tmpfs there; nothing the
# command writes comes back, except through its stdout and stderr, which are
# streamed to this script's stdout.
#
# Options:
#   --timeout SECS  kill the VM after SECS seconds (default $VCAN_VM_TIMEOUT or
#                   600); the script then exits 124
#   --cache FILE    copy FILE into the guest's RAM and bind it over its own
#                   path before CMD starts. Not needed with the default 9p
#                   cache=loose, where the guest keeps what it read once (CMD
#                   is not copied: running a test binary from 9p is faster
#                   than copying it first); useful with VCAN_VM_9P=cache=none,
#                   where every file access costs a round trip (~10 ms)
#   --systemd       boot systemd as PID 1 instead, on a writable root (the
#                   host's / read-only below a tmpfs, overlayfs), and run
#                   CMD as a service, vcan-vm-command.service, once the
#                   system is up (guest-systemd.sh); CMD sees
#                   VCAN_VM_SYSTEMD=1 and may install and start units. No
#                   vcan interfaces are made for it: systemd-networkd or CMD
#                   makes those it needs
# Environment: VCAN_VM_DIR (cache of the guest image, see setup.sh),
#   VCAN_VM_KEEP=1 keeps the run directory (console log) for a post-mortem,
#   VCAN_VM_9P=OPTS mount options for the host's root in the guest (default
#   cache=loose: the guest caches what it read, which makes starting a
#   program 5-10 times faster than cache=none; host files changed while the
#   guest runs may then look stale to it),
#   VCAN_VM_CPU the emulated CPU model (default qemu64 raised to x86-64-v2,
#   qemu64,+ssse3,+sse4.1,+sse4.2,+popcnt: numpy 2.4, which the opendbc
#   peer imports, dies of SIGILL on plain qemu64 (seen 2026-12-18); not
#   -cpu max, whose AVX-512 and friends TCG emulates slowly and glibc's
#   string functions pick: the node with telemetry on took 1.8 ms a frame
#   instead of 0.5 ms and fell 40 % behind the wall clock; measured 2026-12-13),
#   VCAN_VM_OPENBLAS_CORETYPE the guest's OPENBLAS_CORETYPE (default NEHALEM,
#   whatever the host's says; see below),
#   VCAN_VM_TCG extra -accel tcg options (e.g. thread=single),
#   VCAN_VM_MEM guest memory in MiB
#   (default 1024; its tmpfs /tmp and /run hold half of it: an hour-long
#   soak's files want more).
# Exit status: CMD's; 124 on timeout; 125 when the guest failed before or
# around CMD (its kernel console is then printed to stderr); 77 when
# setup.sh finds the guest cannot be set up on this machine.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
timeout_s=${VCAN_VM_TIMEOUT:-600}
# The guest's CPU, not the host's, is what OpenBLAS (numpy's, under the
# opendbc peer) runs on: a host environment that names the host's core
# (OPENBLAS_CORETYPE=Haswell, set on these machines' images, seen
# 2026-12-24) makes it pick AVX2 kernels that die of SIGILL in the
# x86-64-v2 guest. Name the guest's level, Nehalem, unless
# VCAN_VM_OPENBLAS_CORETYPE says otherwise (with a raised VCAN_VM_CPU).
export OPENBLAS_CORETYPE=${VCAN_VM_OPENBLAS_CORETYPE:-NEHALEM}
cache=()
systemd=0
while (($#)); do
    case $1 in
        --timeout) timeout_s=$2; shift 2 ;;
        --cache) cache+=("$(realpath "$2")"); shift 2 ;;
        --systemd) systemd=1; shift ;;
        --) shift; break ;;
        -*) echo "run-in-vm.sh: unknown option $1" >&2; exit 2 ;;
        *) break ;;
    esac
done
(($#)) || { echo "usage: run-in-vm.sh [--timeout SECS] [--cache FILE]... [--systemd] [--] CMD [ARG...]" >&2; exit 2; }

rc=0
bash "$here/setup.sh" || rc=$?
((rc == 0)) || exit "$rc"
repo=$(cd "$here/../.." && pwd)
vmdir=$(realpath -m "${VCAN_VM_DIR:-${CARGO_TARGET_DIR:-$repo/target}/vcan-vm}")
# shellcheck source=/dev/null
source "$vmdir/vm.env" # KERNEL, INITRD

mkdir -p "$vmdir/runs"
run=$(mktemp -d "$vmdir/runs/run.XXXXXX")
[[ ${VCAN_VM_KEEP:-} == 1 ]] || trap 'rm -rf "$run"' EXIT
io=$run/io
mkdir "$io"
cp "$here/guest-run.sh" "$here/guest-systemd.sh" "$io/"
printf '%s\0' "$@" >"$io/argv"
env -0 >"$io/env"
pwd >"$io/cwd"
: >"$io/cache"
((${#cache[@]} == 0)) || printf '%s\0' "${cache[@]}" >"$io/cache"

append="console=ttyS0 quiet loglevel=3 panic=-1 vcanvm.9p=${VCAN_VM_9P:-cache=loose}"
if ((systemd)); then
    # Boot straight to the command (guest-systemd.sh). Masked: the host's
    # timers (apt-daily and the like would run apt in the guest), and sysinit
    # units that only cost boot time in a throwaway guest.
    append+=" vcanvm.init=systemd systemd.unit=vcan-vm.target"
    for u in timers.target systemd-timesyncd.service systemd-pstore.service \
             systemd-random-seed.service systemd-binfmt.service \
             proc-sys-fs-binfmt_misc.automount systemd-firstboot.service \
             systemd-machine-id-commit.service systemd-hwdb-update.service \
             systemd-journal-catalog-update.service ldconfig.service; do
        append+=" systemd.mask=$u"
    done
fi
what=guest
if ((systemd)); then what="guest (systemd as PID 1)"; fi
echo "vcan-vm: booting the $what for: $*" >&2
t0=$(date +%s.%N)
timeout --kill-after=10 "$timeout_s" \
    qemu-system-x86_64 -accel "tcg${VCAN_VM_TCG:+,$VCAN_VM_TCG}" -cpu "${VCAN_VM_CPU:-qemu64,+ssse3,+sse4.1,+sse4.2,+popcnt}" -nographic -no-reboot -m "${VCAN_VM_MEM:-1024}" -smp 2 \
    -nodefaults -nic none -monitor none -serial "file:$run/console.log" -serial stdio \
    -kernel "$KERNEL" -initrd "$INITRD" \
    -append "$append" \
    -virtfs local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap \
    -virtfs "local,path=$io,mount_tag=vmio,security_model=none,multidevs=remap" \
    </dev/null &
# timeout(1) puts QEMU in a process group of its own, out of reach of a
# Ctrl-C or of whoever stops this script: pass such a signal on.
qpid=$!
interrupted=0
trap 'interrupted=1; kill -TERM "$qpid" 2>/dev/null || true' INT TERM HUP
while :; do
    if wait "$qpid"; then qrc=0; else qrc=$?; fi
    kill -0 "$qpid" 2>/dev/null || break
done
t1=$(date +%s.%N)
if ((interrupted)); then
    echo "vcan-vm: interrupted; the guest was stopped" >&2
    exit 130
fi

# The kernel console, without carriage returns and terminal escapes.
show_console() {
    tr -d '\r' <"$run/console.log" | sed 's/\x1b\[[0-9;?]*[A-Za-z]//g; s/\x1bc//g' |
        tail -n 40 >&2 || true
}
if [[ -s $io/started ]]; then
    awk -v t0="$t0" -v t1="$t1" -v ts="$(stat -c %.9Y "$io/started")" \
        'BEGIN { printf "vcan-vm: boot to command %.1f s, VM wall time %.1f s\n", ts - t0, t1 - t0 }' >&2
fi
if ((qrc == 124 || qrc == 137)); then
    echo "vcan-vm: timed out after $timeout_s s; the guest's console said:" >&2
    show_console
    exit 124
fi
status=$(cat "$io/rc" 2>/dev/null || true)
if [[ ! $status =~ ^[0-9]+$ ]]; then
    echo "vcan-vm: the guest gave no exit status (qemu exited $qrc); its console said:" >&2
    show_console
    exit 125
fi
exit "$status"

#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for tests/slurm_sweep.rs and for
# trying sweep.sbatch and merge.sbatch by hand (docs/calibration.md).
#
#   eval "$(scripts/slurm/setup.sh)"   # prints `export SLURM_CONF=…` on stdout
#   sinfo; sbatch …
#
# 1. Installs Debian's slurm-wlm and munge if their commands are missing.
# 2. Writes a private slurm.conf for this node: everything (config, munge key
#    and socket, state, spool, pid and log files) lives in $SLURM_DIR, default
#    ${CARGO_TARGET_DIR:-<repo>/target}/slurm; /etc/slurm and /etc/munge are
#    neither read nor written, so a machine that is a real cluster's node
#    keeps its own. Slurm's daemons and clients find the file by $SLURM_CONF.
# 3. Starts munged, slurmctld and slurmd (directly: there may be no systemd,
#    and the Debian units would take the system's config), unless they are
#    already running with this config, and waits until the node takes jobs.
#    A changed slurm.conf restarts the daemons this script started.
#
# Ports: $SLURM_CTLD_PORT and $SLURMD_PORT, by default a pair in 17000–18999
# chosen by $SLURM_DIR, not Slurm's 6817/6818: neither a system cluster's
# daemons nor a second checkout's cluster (another target directory) take
# them first. A running cluster of this directory keeps its pair; otherwise
# the first free pair from there is taken (daemons of a deleted checkout at
# the same path may still hold the directory's own).
# Exit status: 0 ready; 77 impossible here (not root, no apt-get, or the
# packages not to be had from the configured sources); anything else is a
# failure, with the daemons' log tails on stderr.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(cd "$here/../.." && pwd)
target=${CARGO_TARGET_DIR:-$repo/target}
dir=$(realpath -m "${SLURM_DIR:-$target/slurm}")
port=$((17000 + $(cksum <<<"$dir" | cut -d' ' -f1) % 1000 * 2))

log() { echo "slurm setup: $*" >&2; }
cannot() { log "$*"; exit 77; }

mkdir -p "$dir"
# One setup at a time: tests in parallel processes may call this together.
# A lock opened for reading does for flock: a user who may not write the
# directory that root set up can still find the cluster running there.
{ exec 9>>"$dir/setup.lock"; } 2>/dev/null || exec 9<"$dir/setup.lock"
flock 9

# Something listens on 127.0.0.1:PORT.
listening() { (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }
# This directory's slurmctld is running (by its pid file).
ours_running() {
    local pid
    [[ -s $dir/run/slurmctld.pid ]] && pid=$(<"$dir/run/slurmctld.pid") &&
        [[ $pid =~ ^[0-9]+$ ]] && [[ $(cat "/proc/$pid/comm" 2>/dev/null) == slurmctld ]]
}
if [[ -z ${SLURM_CTLD_PORT:-} && -z ${SLURMD_PORT:-} ]]; then
    if ours_running && [[ -s $dir/slurm.conf ]]; then
        port=$(sed -n 's/^SlurmctldPort=//p' "$dir/slurm.conf")
    else
        for ((i = 0; i < 1000; i++)); do
            listening "$port" || listening $((port + 1)) || break
            port=$((17000 + (port - 17000 + 2) % 2000))
        done
    fi
fi
ctld_port=${SLURM_CTLD_PORT:-$port}
slurmd_port=${SLURMD_PORT:-$((port + 1))}

# --- 1. packages -------------------------------------------------------------
commands=(slurmctld slurmd sbatch squeue scontrol sinfo munged munge unmunge)
missing=()
for c in "${commands[@]}"; do
    command -v "$c" >/dev/null || missing+=("$c")
done
if ((${#missing[@]})); then
    packages=(slurm-wlm munge)
    if [[ $(id -u) != 0 ]] || ! command -v apt-get >/dev/null; then
        cannot "missing ${missing[*]}; cannot install ${packages[*]} (need root and apt-get)"
    fi
    log "installing ${packages[*]} (once per machine; log: $dir/apt.log)"
    export DEBIAN_FRONTEND=noninteractive
    # --no-remove: never take away what the machine came with. The lock
    # timeout makes apt wait for another installer (tests/vcan/setup.sh in a
    # parallel test) instead of failing on dpkg's lock.
    apt_opts=(-y -qq --no-install-recommends --no-remove -o Dpkg::Use-Pty=0
              -o DPkg::Lock::Timeout=600)
    : >"$dir/apt.log"
    have_candidates() {
        local p
        for p in "${packages[@]}"; do
            # Not `| grep -q`: grep's early exit would fail the pipe (pipefail).
            [[ $(apt-cache policy "$p" 2>/dev/null) =~ Candidate:\ [^\(] ]] || return 1
        done
    }
    # Lists older than the mirror make install fail on a 404: update then.
    if ! have_candidates || ! apt-get install "${apt_opts[@]}" "${packages[@]}" >>"$dir/apt.log" 2>&1; then
        if ! apt-get update -qq -o DPkg::Lock::Timeout=600 >>"$dir/apt.log" 2>&1; then
            tail -n 20 "$dir/apt.log" >&2
            cannot "apt-get update failed (no network to the package sources?)"
        fi
        have_candidates || cannot "the package sources have no ${packages[*]} (not Debian?)"
        if ! apt-get install "${apt_opts[@]}" "${packages[@]}" >>"$dir/apt.log" 2>&1; then
            tail -n 30 "$dir/apt.log" >&2
            log "installing failed; the whole log is $dir/apt.log"
            exit 1
        fi
    fi
    for c in "${commands[@]}"; do
        command -v "$c" >/dev/null || { log "$c still missing after installing ${packages[*]}"; exit 1; }
    done
    log "installed"
fi

# --- 2. the config -------------------------------------------------------------
conf=$dir/slurm.conf
host=$(hostname -s)
cpus=$(nproc)
# RealMemory above what the node has would drain it ("Low RealMemory"); the
# sweeps need little, and memory is not a scheduled resource here (CR_Core).
mem_mb=$(awk '/^MemTotal:/ { print int($2 / 1024) }' /proc/meminfo)
((mem_mb > 1024)) && mem_mb=1024
new=$(mktemp "$dir/slurm.conf.XXXXXX" 2>/dev/null || mktemp)
trap 'rm -f "$new"' EXIT
chmod 0644 "$new" # every user's sbatch reads it
cat >"$new" <<EOF
# Written by scripts/slurm/setup.sh; rewritten on every run.
ClusterName=driveline
# 127.0.0.1: the cluster is this machine only, whatever the hostname
# resolves to.
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
# The private munged below, not the system's /run/munge socket.
AuthInfo=socket=$dir/munge/munge.socket
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/run/slurmctld.pid
SlurmdPidFile=$dir/run/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
# No cgroups: containers seldom delegate a cgroup tree to slurmd, and
# proctrack/linuxproc with task/none need none (no CPU binding either; the
# job scripts size their thread pools from the allocation instead).
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
MailProg=/bin/true
# A node that was down (daemons stopped, machine rebooted) takes jobs again
# as soon as its slurmd registers.
ReturnToService=2
# The node as written here, not as probed: a container's view of sockets,
# cores and memory need not match what the kernel reports.
SlurmdParameters=config_overrides
# A job whose afterok can no longer be met (a shard failed) is cancelled
# rather than left pending for ever.
DependencyParameters=kill_invalid_depend
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=main Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
changed=1
cmp -s "$new" "$conf" && changed=0
[[ ! -O $conf ]] || chmod 0644 "$conf"
export SLURM_CONF=$conf

# --- 3. the daemons ----------------------------------------------------------
# Each is started with the lock's descriptor closed (9>&-): a daemon keeping
# it would hold the lock for as long as it runs.
# Ours are known by their pid files; a daemon of the same name that another
# config started is left alone.
pid_of() { # NAME PIDFILE: the pid if that daemon is running, else fail
    local pid
    [[ -s $2 ]] && pid=$(<"$2") && [[ $pid =~ ^[0-9]+$ ]] &&
        [[ $(cat "/proc/$pid/comm" 2>/dev/null) == "$1" ]] && echo "$pid"
}
stop() { # NAME PIDFILE
    local pid i
    pid=$(pid_of "$1" "$2") || return 0
    log "stopping $1 (pid $pid)"
    kill "$pid"
    for ((i = 0; i < 100; i++)); do
        kill -0 "$pid" 2>/dev/null || return 0
        sleep 0.1
    done
    kill -KILL "$pid" 2>/dev/null || true
}
munge_pid=$dir/munge/munged.pid
ctld_pid=$dir/run/slurmctld.pid
slurmd_pid=$dir/run/slurmd.pid
munge_ok() {
    munge -n --socket="$dir/munge/munge.socket" 2>/dev/null |
        unmunge --socket="$dir/munge/munge.socket" >/dev/null 2>&1
}
node_state() { sinfo -h -N -n "$host" -o '%t' 2>/dev/null | head -n 1; }
usable() { [[ $(node_state) =~ ^(idle|mix|alloc|comp)$ ]]; }

if ((!changed)) && pid_of munged "$munge_pid" >/dev/null && pid_of slurmctld "$ctld_pid" >/dev/null &&
    pid_of slurmd "$slurmd_pid" >/dev/null && usable; then
    echo "export SLURM_CONF=$conf"
    exit 0
fi

if [[ $(id -u) != 0 ]]; then
    cannot "the cluster in $dir is not up (or its config is out of date) and slurmd must run as root"
fi

mkdir -p "$dir"/{state,spool,run,log}
# munged refuses a key, socket or log in a directory others may write to;
# others may pass through it (0711), so that any user's sbatch reaches the
# socket. The key itself is root's only (0400).
install -d -m 0711 "$dir/munge"
((changed)) && mv "$new" "$conf"
key=$dir/munge/munge.key
if [[ ! -s $key ]]; then
    (umask 077 && dd if=/dev/urandom of="$key" bs=1024 count=1 status=none)
fi
chmod 0400 "$key"

show_logs() {
    local f
    for f in "$dir/munge/munged.log" "$dir/log/slurmctld.log" "$dir/log/slurmd.log"; do
        [[ -e $f ]] || continue
        echo "--- last lines of $f" >&2
        tail -n 20 "$f" >&2
    done
}
fail() { log "$*"; show_logs; exit 1; }

if ((changed)); then
    # Daemons that run with an older version of the file would not see it.
    stop slurmd "$slurmd_pid"
    stop slurmctld "$ctld_pid"
fi

if ! pid_of munged "$munge_pid" >/dev/null || ! munge_ok; then
    stop munged "$munge_pid"
    # --force: munged as root warns that it runs as root, and would refuse
    # nothing else we do here; its own checks on the key's directory stay.
    munged --force --socket="$dir/munge/munge.socket" --key-file="$key" \
        --pid-file="$munge_pid" --log-file="$dir/munge/munged.log" \
        --seed-file="$dir/munge/munged.seed" 9>&- || fail "munged did not start"
    for ((i = 0; i < 50; i++)); do
        munge_ok && break
        sleep 0.1
    done
    munge_ok || fail "munged runs but does not answer on $dir/munge/munge.socket"
fi

if ! pid_of slurmctld "$ctld_pid" >/dev/null; then
    log "starting slurmctld (log: $dir/log/slurmctld.log)"
    slurmctld 9>&- || fail "slurmctld did not start"
fi
if ! pid_of slurmd "$slurmd_pid" >/dev/null; then
    log "starting slurmd (log: $dir/log/slurmd.log)"
    slurmd 9>&- || fail "slurmd did not start"
fi

# slurmctld marks the node down if it came back with the daemons stopped and
# ReturnToService brings it back when slurmd registers; a node that was
# drained (by hand, or by a probe) is resumed once.
resumed=0
for ((i = 0; i < 600; i++)); do
    usable && break
    # They daemonize before they bind their ports; one that cannot exits then.
    for d in slurmctld:"$ctld_pid" slurmd:"$slurmd_pid"; do
        pid_of "${d%%:*}" "${d#*:}" >/dev/null || fail "${d%%:*} exited (port taken? see its log)"
    done
    state=$(node_state || true)
    if [[ $state =~ drain|drng|down ]] && ((!resumed && i > 50)); then
        log "node $host is $state; resuming it"
        scontrol update nodename="$host" state=resume >&2 || true
        resumed=1
    fi
    sleep 0.1
done
usable || fail "node $host is not taking jobs after 60 s (state: $(node_state || true))"
log "one-node cluster up: $host, $cpus CPUs, SLURM_CONF=$conf"
echo "export SLURM_CONF=$conf"

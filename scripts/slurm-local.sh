#!/usr/bin/env bash
# A one-node SLURM cluster on this machine, for `real sweep --executor slurm` and its test.
#
#   scripts/slurm-local.sh start   # as root: install slurm-wlm and munge (Debian), configure, start
#   scripts/slurm-local.sh stop    # stop slurmd, slurmctld and munged
#   scripts/slurm-local.sh status  # whether the node answers and is idle
#
# The node has this machine's cores and memory. No cgroups are needed (containers often
# have none to give): processes are tracked by their parent (proctrack/linuxproc), tasks are
# not bound (task/none), and there is no accounting database (no slurmdbd, so no `sacct`):
# `real sweep` reads each task's result from files its tasks write. Everything SLURM keeps
# lives under $REAL_SLURM_STATE (default /var/lib/real-slurm): logs, spool, state, pid files.
set -euo pipefail

state="${REAL_SLURM_STATE:-/var/lib/real-slurm}"
conf_dir=/etc/slurm
conf="$conf_dir/slurm.conf"

die() {
    echo "slurm-local: $*" >&2
    exit 1
}

install_packages() {
    if command -v slurmctld >/dev/null && command -v slurmd >/dev/null \
        && command -v munged >/dev/null && command -v sbatch >/dev/null; then
        return
    fi
    [ "$(id -u)" = 0 ] || die "installing slurm-wlm and munge needs root"
    command -v apt-get >/dev/null || die "apt-get not found: install slurm-wlm and munge by hand"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        slurm-wlm munge >/dev/null
}

write_config() {
    local host cpus memory_mb
    host="$(hostname -s)"
    cpus="$(nproc)"
    # What slurmd would report, less a little for the system: RealMemory may not exceed it.
    memory_mb="$(awk '/^MemTotal:/ { print int($2 / 1024 * 0.95) }' /proc/meminfo)"
    if [ -f "$conf" ] && ! grep -q '^# Written by scripts/slurm-local.sh' "$conf"; then
        die "$conf exists and is not this script's: not overwriting a real cluster's config"
    fi
    mkdir -p "$conf_dir" "$state"/{ctld,spool,log}
    cat >"$conf.tmp" <<EOF
# Written by scripts/slurm-local.sh: one node, this machine ($cpus cores, $memory_mb MB).
ClusterName=real-local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
StateSaveLocation=$state/ctld
SlurmdSpoolDir=$state/spool
SlurmctldPidFile=$state/slurmctld.pid
SlurmdPidFile=$state/slurmd.pid
SlurmctldLogFile=$state/log/slurmctld.log
SlurmdLogFile=$state/log/slurmd.log
# Finished jobs stay visible to \`scontrol show job\` for 10 minutes.
MinJobAge=600
NodeName=$host CPUs=$cpus RealMemory=$memory_mb State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
    mv "$conf.tmp" "$conf"
}

start_munge() {
    if pgrep -x munged >/dev/null; then
        return
    fi
    if [ ! -s /etc/munge/munge.key ]; then
        if command -v mungekey >/dev/null; then
            mungekey --create --force
        else
            dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
        fi
    fi
    chown munge:munge /etc/munge/munge.key 2>/dev/null || true
    chmod 400 /etc/munge/munge.key
    mkdir -p /run/munge /var/log/munge /var/lib/munge
    chown munge:munge /run/munge /var/log/munge /var/lib/munge 2>/dev/null || true
    if id munge >/dev/null 2>&1; then
        runuser -u munge -- munged
    else
        munged --force
    fi
}

node_state() {
    sinfo --noheader --nodes="$(hostname -s)" --format=%T 2>/dev/null | head -n 1
}

start() {
    install_packages
    write_config
    start_munge
    pgrep -x slurmctld >/dev/null || slurmctld
    pgrep -x slurmd >/dev/null || slurmd
    # A node stays `down` or `unknown` until slurmd has registered.
    local state_now=""
    for _ in $(seq 60); do
        state_now="$(node_state || true)"
        case "$state_now" in
        idle | mixed | allocated) break ;;
        down* | drain*) scontrol update nodename="$(hostname -s)" state=resume 2>/dev/null || true ;;
        esac
        sleep 1
    done
    case "$state_now" in
    idle | mixed | allocated) echo "slurm-local: node $(hostname -s) is $state_now" ;;
    *) die "the node is '${state_now:-not answering}' after 60 s; see $state/log/" ;;
    esac
}

stop_daemon() {
    local name="$1" pidfile="$2"
    [ -s "$pidfile" ] || return 0
    local pid
    pid="$(cat "$pidfile")"
    kill "$pid" 2>/dev/null || return 0
    for _ in $(seq 30); do
        kill -0 "$pid" 2>/dev/null || return 0
        sleep 0.5
    done
    echo "slurm-local: $name ($pid) did not stop" >&2
}

stop() {
    stop_daemon slurmd "$state/slurmd.pid"
    stop_daemon slurmctld "$state/slurmctld.pid"
    stop_daemon munged /run/munge/munged.pid
    echo "slurm-local: stopped"
}

case "${1:-}" in
start) start ;;
stop) stop ;;
status)
    s="$(node_state || true)"
    echo "node $(hostname -s): ${s:-not answering}"
    [ -n "$s" ]
    ;;
*) die "usage: $0 start|stop|status" ;;
esac

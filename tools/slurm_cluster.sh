#!/bin/sh
# A throw-away one-node Slurm cluster (Debian's slurm-wlm + munge), for
# tests/sweep.rs and for trying `torqueloop sweep slurm` on one machine.
#
#   tools/slurm_cluster.sh start DIR   # prints `export SLURM_CONF=DIR/slurm.conf`
#   tools/slurm_cluster.sh stop DIR
#
# Everything lives in DIR (a fresh directory: munge key and socket, the
# controller's StateSaveLocation, the spool, the logs, the pid files and
# its own slurm.conf, passed to the daemons with -f and to the clients with
# SLURM_CONF), so nothing in /etc/slurm or /etc/munge is needed or touched
# and no state of an earlier cluster is reused. The ports are chosen from
# this script's PID so that two clusters on one machine do not meet.
# The daemons are stopped by their PIDs. Needs root (slurmd runs jobs as
# their user; munged runs as the munge user).
# What this is based on: /work/shared/notes/slurm-on-this-vm.md.
set -eu

usage() { echo "usage: $0 start|stop DIR" >&2; exit 2; }
[ $# -eq 2 ] || usage
cmd=$1
dir=$2

need() {
    for c in "$@"; do
        command -v "$c" >/dev/null 2>&1 || { echo "slurm_cluster: $c not found (apt-get install slurm-wlm munge)" >&2; exit 1; }
    done
}

stop_pid() { # pidfile name
    [ -f "$1" ] || return 0
    pid=$(cat "$1" 2>/dev/null || true)
    [ -n "$pid" ] || return 0
    if kill "$pid" 2>/dev/null; then
        i=0
        while kill -0 "$pid" 2>/dev/null && [ $i -lt 100 ]; do sleep 0.1; i=$((i + 1)); done
        kill -9 "$pid" 2>/dev/null || true
    fi
    rm -f "$1"
}

case "$cmd" in
start)
    [ "$(id -u)" -eq 0 ] || { echo "slurm_cluster: needs root" >&2; exit 1; }
    need munged munge slurmctld slurmd sinfo sbatch
    mkdir -p "$dir"
    dir=$(cd "$dir" && pwd)
    [ ! -e "$dir/slurm.conf" ] || { echo "slurm_cluster: $dir already has a cluster (stop it, use a fresh directory)" >&2; exit 1; }
    mkdir -p "$dir/munge" "$dir/state" "$dir/spool" "$dir/log" "$dir/run"
    chmod 755 "$dir"
    # munge: its own key, socket, pid, log and seed in DIR/munge
    dd if=/dev/urandom bs=1 count=1024 of="$dir/munge/munge.key" 2>/dev/null
    chown -R munge:munge "$dir/munge"
    chmod 700 "$dir/munge"
    chmod 400 "$dir/munge/munge.key"
    su -s /bin/sh munge -c "munged --force --key-file=$dir/munge/munge.key --socket=$dir/munge/munge.socket \
        --pid-file=$dir/munge/munged.pid --log-file=$dir/munge/munged.log --seed-file=$dir/munge/munged.seed"
    i=0
    until munge -S "$dir/munge/munge.socket" -n </dev/null | unmunge -S "$dir/munge/munge.socket" >/dev/null 2>&1; do
        i=$((i + 1)); [ $i -lt 50 ] || { echo "slurm_cluster: munged did not start" >&2; cat "$dir/munge/munged.log" >&2 || true; exit 1; }
        sleep 0.1
    done
    cp "$dir/munge/munged.pid" "$dir/run/munged.pid"
    host=$(hostname -s)
    port=$((20000 + ($$ % 4000) * 2))
    cat >"$dir/slurm.conf" <<CONF
ClusterName=tl
SlurmctldHost=$host
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=root
AuthType=auth/munge
AuthInfo=socket=$dir/munge/munge.socket
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/run/slurmctld.pid
SlurmdPidFile=$dir/run/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ReturnToService=2
NodeName=$host CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF
    slurmctld -f "$dir/slurm.conf"
    slurmd -f "$dir/slurm.conf"
    export SLURM_CONF="$dir/slurm.conf"
    i=0
    until [ "$(sinfo -h -o %t 2>/dev/null | head -n1)" = "idle" ]; do
        i=$((i + 1))
        if [ $i -ge 300 ]; then
            echo "slurm_cluster: the node did not become idle; logs:" >&2
            tail -n 20 "$dir/log/slurmctld.log" "$dir/log/slurmd.log" >&2 || true
            exit 1
        fi
        sleep 0.1
    done
    echo "export SLURM_CONF=$dir/slurm.conf"
    ;;
stop)
    [ -d "$dir" ] || exit 0
    dir=$(cd "$dir" && pwd)
    stop_pid "$dir/run/slurmd.pid"
    stop_pid "$dir/run/slurmctld.pid"
    stop_pid "$dir/run/munged.pid"
    rm -f "$dir/munge/munged.pid"
    ;;
*) usage ;;
esac

#!/usr/bin/env bash
# A single-node Slurm cluster on localhost for `cargo xtask slurm-test`: munged, slurmctld and
# slurmd (as root), with a minimal slurm.conf and all their state under one directory.
#   cluster.sh install        apt-get install slurm-wlm munge (exit 3 when that is impossible)
#   cluster.sh start DIR      write DIR/slurm.conf, start the daemons (idempotent: a cluster
#                             already running from DIR is kept), wait for the node to be idle
#   cluster.sh stop DIR       stop the daemons started from DIR (munged too, if it started it)
# Every command of the cluster needs SLURM_CONF=DIR/slurm.conf (the test sets it).
set -euo pipefail

cmd="${1:-}"
dir="${2:-}"

install() {
  if command -v sbatch >/dev/null && command -v slurmctld >/dev/null \
    && command -v slurmd >/dev/null && command -v munged >/dev/null; then
    return 0
  fi
  if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    echo "cluster.sh: slurm-wlm and munge are not installed and apt-get is not usable here" >&2
    exit 3
  fi
  export DEBIAN_FRONTEND=noninteractive
  # The daemons are started by start below, not by the package scripts.
  if ! { apt-get update -qq && apt-get install -y -qq --no-install-recommends slurm-wlm munge; } \
    >&2; then
    echo "cluster.sh: apt-get install slurm-wlm munge failed" >&2
    exit 3
  fi
}

start() {
  mkdir -p "$dir/state" "$dir/spool" /run/munge
  export SLURM_CONF="$dir/slurm.conf"
  cat >"$SLURM_CONF" <<CONF
ClusterName=dynode-test
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
SlurmctldPort=6817
SlurmdPort=6818
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$(nproc) RealMemory=4000 State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
  if ! munge -n >/dev/null 2>&1; then
    chown -R munge:munge /run/munge 2>/dev/null || true
    if id munge >/dev/null 2>&1; then
      runuser -u munge -- /usr/sbin/munged
    else
      /usr/sbin/munged --force
    fi
    # Ours to stop (a munged that was already running is left alone).
    cp /run/munge/munged.pid "$dir/munged.pid"
  fi
  munge -n | unmunge >/dev/null
  running() { [ -f "$dir/$1.pid" ] && kill -0 "$(cat "$dir/$1.pid")" 2>/dev/null; }
  running slurmctld || /usr/sbin/slurmctld -f "$SLURM_CONF"
  running slurmd || /usr/sbin/slurmd -f "$SLURM_CONF" -N localhost
  for _ in $(seq 60); do
    state="$(sinfo -h -N -o %T 2>/dev/null || true)"
    if [ "$state" = idle ]; then
      echo "cluster.sh: node localhost idle (SLURM_CONF=$SLURM_CONF)"
      return 0
    fi
    # A node left down by an earlier run comes back.
    scontrol update nodename=localhost state=resume >/dev/null 2>&1 || true
    sleep 1
  done
  echo "cluster.sh: the node did not become idle (state: ${state:-none}); logs in $dir" >&2
  tail -n 20 "$dir/slurmctld.log" "$dir/slurmd.log" >&2 || true
  exit 1
}

stop() {
  for d in slurmd slurmctld munged; do
    if [ -f "$dir/$d.pid" ]; then
      pid="$(cat "$dir/$d.pid")"
      kill "$pid" 2>/dev/null || true
      for _ in $(seq 20); do kill -0 "$pid" 2>/dev/null || break; sleep 0.5; done
    fi
  done
}

case "$cmd" in
  install) install ;;
  start) [ -n "$dir" ] || { echo "usage: cluster.sh start DIR" >&2; exit 2; }; start ;;
  stop) [ -n "$dir" ] || { echo "usage: cluster.sh stop DIR" >&2; exit 2; }; stop ;;
  *) echo "usage: cluster.sh install | start DIR | stop DIR" >&2; exit 2 ;;
esac

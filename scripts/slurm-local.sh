#!/usr/bin/env bash
# A real single-node SLURM on localhost for tests: install (Debian slurm-wlm +
# munge, only if missing), start munged, slurmctld and slurmd with a minimal
# slurm.conf in a private state folder, and stop them again.
#
#   scripts/slurm-local.sh start   # prints the state folder; exports nothing
#   scripts/slurm-local.sh stop
#   scripts/slurm-local.sh env     # lines to eval: SLURM_CONF=...
#
# Everything (config, spool, state, logs, pid files) lives under
# ${MIDSOLE_SLURM_DIR:-/tmp/midsole-slurm}; ports 16817/16818 on 127.0.0.1.
set -euo pipefail

DIR="${MIDSOLE_SLURM_DIR:-/tmp/midsole-slurm}"
CONF="$DIR/slurm.conf"
CTLD_PORT="${MIDSOLE_SLURM_CTLD_PORT:-16817}"
SLURMD_PORT="${MIDSOLE_SLURM_D_PORT:-16818}"

install_if_missing() {
  local missing=()
  for p in slurm-wlm munge; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "slurm-local: installing ${missing[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  fi
}

write_conf() {
  mkdir -p "$DIR"/{state,spool,log,run}
  local host cpus mem
  host="$(hostname -s)"
  cpus="$(nproc)"
  mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 512 ))
  cat >"$CONF" <<EOF
ClusterName=midsole-local
SlurmctldHost=${host}(127.0.0.1)
SlurmctldPort=${CTLD_PORT}
SlurmdPort=${SLURMD_PORT}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/run/slurmctld.pid
SlurmdPidFile=$DIR/run/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
MinJobAge=300
KillWait=5
Waittime=0
NodeName=${host} NodeAddr=127.0.0.1 CPUs=${cpus} RealMemory=${mem} State=UNKNOWN
PartitionName=local Nodes=${host} Default=YES MaxTime=INFINITE State=UP
EOF
}

start() {
  install_if_missing
  write_conf
  # munge: key and daemon (--force: tolerate the permissions of a fresh /etc/munge)
  if [ ! -s /etc/munge/munge.key ]; then
    mkdir -p /etc/munge
    dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
    chmod 400 /etc/munge/munge.key
    chown munge:munge /etc/munge/munge.key 2>/dev/null || true
  fi
  mkdir -p /run/munge /var/log/munge /var/lib/munge
  chown munge:munge /run/munge /var/log/munge /var/lib/munge 2>/dev/null || true
  if ! pgrep -x munged >/dev/null; then
    if id munge >/dev/null 2>&1; then
      su -s /bin/sh munge -c "munged --force" 2>/dev/null || munged --force
    else
      munged --force
    fi
  fi
  stop_daemons
  SLURM_CONF="$CONF" slurmctld -f "$CONF"
  SLURM_CONF="$CONF" slurmd -f "$CONF"
  # wait until the node is idle
  for _ in $(seq 1 60); do
    if SLURM_CONF="$CONF" sinfo -h -o '%t' 2>/dev/null | grep -qE '^(idle|mix)'; then
      echo "$DIR"
      return 0
    fi
    sleep 1
  done
  echo "slurm-local: node did not become idle; see $DIR/log" >&2
  SLURM_CONF="$CONF" sinfo >&2 || true
  return 1
}

stop_daemons() {
  for f in "$DIR/run/slurmd.pid" "$DIR/run/slurmctld.pid"; do
    if [ -s "$f" ]; then
      kill "$(cat "$f")" 2>/dev/null || true
    fi
  done
  for _ in $(seq 1 20); do
    pgrep -f "slurm(ctld|d) -f $CONF" >/dev/null || break
    sleep 0.5
  done
  pkill -9 -f "slurm(ctld|d) -f $CONF" 2>/dev/null || true
  rm -f "$DIR/run/"*.pid
}

case "${1:-}" in
  start) start ;;
  stop) stop_daemons ;;
  env) echo "SLURM_CONF=$CONF" ;;
  *) echo "usage: $0 start|stop|env" >&2; exit 2 ;;
esac

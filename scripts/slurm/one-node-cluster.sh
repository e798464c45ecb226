#!/usr/bin/env bash
# A Slurm cluster of one node (this host) whose whole state lives in one folder: for trying
# scripts/slurm/map.sh without a real cluster, and for the test tests/scripts/slurm_map_test.sh.
#
#   scripts/slurm/one-node-cluster.sh start DIR   writes DIR/slurm.conf and a fresh munge key,
#                                                 starts munged, slurmctld and slurmd, waits until
#                                                 sinfo shows the node idle
#   scripts/slurm/one-node-cluster.sh status DIR  sinfo and squeue of that cluster
#   scripts/slurm/one-node-cluster.sh stop DIR    stops the three daemons it started (by their PIDs)
#
# Then `export SLURM_CONF=DIR/slurm.conf` points sbatch, squeue and sinfo at it. Needs Debian's
# slurm-wlm and munge (scripts/install-deps.sh). Runs as root (slurmd runs jobs as their user) or
# as another user, whose jobs it then runs as that user only. No systemd, no cgroups: processes
# are tracked by their parent (proctrack/linuxproc), so it also works in a container. The ports
# are free ones picked at start; the node offers the CPUs that `slurmd -C` sees.
# Exit status: 0 on success; 1 with the reason and the daemons' log tails when a daemon does not
# come up (nothing is left running then).
# ONE_NODE_WAIT_S (default 60): how long start waits for the node to be idle.
set -euo pipefail

usage() {
  echo "usage: $0 start|stop|status DIR" >&2
  exit 2
}
[ $# -eq 2 ] || usage
ACTION=$1
mkdir -p "$2"
DIR=$(cd "$2" && pwd)
CONF=$DIR/slurm.conf
export SLURM_CONF=$CONF
WAIT_S=${ONE_NODE_WAIT_S:-60}

fail() {
  echo "one-node-cluster: $*" >&2
  for log in "$DIR"/log/*.log; do
    [ -f "$log" ] || continue
    echo "--- last lines of $log" >&2
    tail -n 15 "$log" >&2
  done
  stop_daemons
  exit 1
}

need() {
  command -v "$1" >/dev/null 2>&1 || {
    echo "one-node-cluster: $1 not found (Debian packages slurm-wlm and munge: bash scripts/install-deps.sh)" >&2
    exit 1
  }
}

# A TCP port nothing listens on (first free one from a random start).
free_port() {
  local p=$((20000 + RANDOM % 20000))
  while (exec 3<>"/dev/tcp/127.0.0.1/$p") 2>/dev/null; do p=$((p + 1)); done
  echo "$p"
}

# Stops a daemon by the PID its pid file names, if that process is still the daemon.
stop_pid_file() {
  local file=$1 name=$2 pid
  [ -f "$file" ] || return 0
  pid=$(cat "$file" 2>/dev/null || true)
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null && grep -q "$name" "/proc/$pid/comm" 2>/dev/null; then
    kill "$pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -0 "$pid" 2>/dev/null && kill -9 "$pid" 2>/dev/null || true
  fi
  rm -f "$file"
}

stop_daemons() {
  stop_pid_file "$DIR/run/slurmd.pid" slurmd
  stop_pid_file "$DIR/run/slurmctld.pid" slurmctld
  stop_pid_file "$DIR/run/munged.pid" munged
}

write_conf() {
  local user node cpus_line ctld_port slurmd_port
  user=$(id -un)
  node=$(hostname -s)
  # The hardware as slurmd sees it (CPUs, sockets, cores, threads, memory), so it registers.
  cpus_line=$(slurmd -C | head -n 1 | sed -e 's/^NodeName=[^ ]* //' -e 's/ RealMemory=[0-9]*//')
  ctld_port=$(free_port)
  slurmd_port=$(free_port)
  [ "$slurmd_port" != "$ctld_port" ] || slurmd_port=$((ctld_port + 1))
  cat >"$CONF" <<EOF
# One-node Slurm cluster written by scripts/slurm/one-node-cluster.sh; all state under $DIR.
ClusterName=mgps
SlurmctldHost=$node(127.0.0.1)
SlurmUser=$user
SlurmdUser=$user
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$DIR/run/munge.socket
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/run/slurmctld.pid
SlurmdPidFile=$DIR/run/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
# No cgroups (containers without systemd): track job processes by parentage.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
MailProg=/bin/true
# Tasks share the node by core, so array tasks run side by side.
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
SlurmdTimeout=60
InactiveLimit=0
KillWait=5
# Finished jobs are forgotten 10 s after their end (default 300): sbatch --wait polls at most
# every MinJobAge / 2 seconds (else every 32 s), so a short test does not wait half a minute.
MinJobAge=10
MaxArraySize=100001
MaxJobCount=200000
NodeName=$node NodeAddr=127.0.0.1 $cpus_line State=UNKNOWN
PartitionName=mgps Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
}

start() {
  need munged
  need slurmctld
  need slurmd
  need sinfo
  if [ -f "$DIR/run/slurmctld.pid" ] && kill -0 "$(cat "$DIR/run/slurmctld.pid")" 2>/dev/null; then
    echo "one-node-cluster: already running in $DIR (stop it first)" >&2
    exit 1
  fi
  mkdir -p "$DIR/run" "$DIR/state" "$DIR/spool" "$DIR/log"
  chmod 755 "$DIR/run"
  rm -f "$DIR"/log/*.log
  write_conf

  # munge: a key of our own (munged wants it private to its user).
  local key=$DIR/run/munge.key
  if [ ! -s "$key" ]; then
    (umask 077 && dd if=/dev/urandom of="$key" bs=1 count=1024 status=none)
  fi
  chmod 400 "$key"
  # --force: munged refuses some set-ups (run as root, a world-writable /tmp above DIR)
  # that are fine for a private test cluster.
  munged --force --key-file="$key" --socket="$DIR/run/munge.socket" --pid-file="$DIR/run/munged.pid" \
    --log-file="$DIR/log/munged.log" --seed-file="$DIR/run/munged.seed" \
    || fail "munged did not start"
  for _ in $(seq 50); do [ -S "$DIR/run/munge.socket" ] && break; sleep 0.1; done
  [ -S "$DIR/run/munge.socket" ] || fail "munged made no socket $DIR/run/munge.socket"
  if command -v munge >/dev/null && command -v unmunge >/dev/null; then
    munge -S "$DIR/run/munge.socket" -n | unmunge -S "$DIR/run/munge.socket" >/dev/null \
      || fail "munge cannot encode and decode a credential through $DIR/run/munge.socket"
  fi

  # -c: clear the state of an earlier start in DIR (a fresh cluster every start).
  slurmctld -f "$CONF" -c || fail "slurmctld did not start"
  slurmd -f "$CONF" || fail "slurmd did not start"

  local state=""
  for _ in $(seq "$((WAIT_S * 2))"); do
    state=$(sinfo -h -N -o '%T' 2>/dev/null | head -n 1 || true)
    [ "$state" = "idle" ] && break
    for d in slurmctld slurmd munged; do
      local pid
      pid=$(cat "$DIR/run/$d.pid" 2>/dev/null || true)
      [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null || fail "$d exited while starting"
    done
    sleep 0.5
  done
  [ "$state" = "idle" ] || fail "the node is not idle after ${WAIT_S} s (sinfo says '${state:-nothing}')"
  echo "one-node-cluster: node $(hostname -s) idle ($(sinfo -h -N -o '%c') CPUs); export SLURM_CONF=$CONF"
}

case "$ACTION" in
  start) start ;;
  stop)
    stop_daemons
    echo "one-node-cluster: stopped ($DIR)"
    ;;
  status)
    [ -f "$CONF" ] || { echo "one-node-cluster: no $CONF" >&2; exit 1; }
    sinfo -N -l
    squeue
    ;;
  *) usage ;;
esac

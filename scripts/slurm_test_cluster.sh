#!/usr/bin/env bash
# Brings up and tears down a throwaway single-node Slurm cluster (a private munged, slurmctld
# and slurmd, all state inside one directory, listening on 127.0.0.1 only) for tests.
#
#   scripts/slurm_test_cluster.sh start [DIR]  # prints one line: export SLURM_CONF=DIR/slurm.conf
#   scripts/slurm_test_cluster.sh stop DIR     # kills that cluster's daemons, removes DIR
#   scripts/slurm_test_cluster.sh status DIR   # exit 0 if the cluster answers sinfo
#
# Typical use: eval "$(scripts/slurm_test_cluster.sh start)"; ...; scripts/slurm_test_cluster.sh
# stop "$(dirname "$SLURM_CONF")". Only the export line goes to stdout; everything else goes to
# stderr. A detached watchdog stops the cluster after FACEMVS_SLURM_TTL seconds (default 3600)
# so a crashed test never leaves daemons behind. No slurmdbd: finished jobs are recorded by
# jobcomp/filetxt and read back with `sacct -c`. Exits 77 (ctest skip) without Slurm/munge.
set -euo pipefail

SELF=$(readlink -f "$0")
# The daemons live in sbin, which a non-root PATH often lacks.
export PATH="$PATH:/usr/sbin:/sbin"
# Serialises port choice between concurrent starts until the daemons hold their ports.
PORT_LOCK=/tmp/facemvs-slurm-ports.lock
# Marks a directory as made by this script, so `stop` never deletes anything else.
MARKER=.facemvs-slurm-test-cluster
START_TIMEOUT=60

log() { echo "slurm_test_cluster: $*" >&2; }
die() { log "error: $*"; exit 1; }

usage() {
  echo "usage: $0 start [DIR] | stop DIR | status DIR" >&2
  exit 2
}

require_binaries() {
  local b
  for b in munged slurmctld slurmd sinfo squeue sbatch scancel sacct; do
    if ! command -v "$b" > /dev/null; then
      echo "slurm_test_cluster: $b not found; run scripts/setup.sh to install slurm-wlm and munge." >&2
      exit 77
    fi
  done
}

# Absolute path without requiring the directory to exist.
abspath() {
  case $1 in
    /*) echo "$1" ;;
    *) echo "$PWD/$1" ;;
  esac
}

# Prints the pid recorded in DIR/NAME.pid if that process is alive and still belongs to DIR
# (its command line names DIR), so a recycled pid of another process is never signalled.
owned_pid() {
  local dir=$1 name=$2 pid cmdline
  [ -r "$dir/$name.pid" ] || return 1
  pid=$(tr -dc 0-9 < "$dir/$name.pid")
  [ -n "$pid" ] && [ -r "/proc/$pid/cmdline" ] || return 1
  cmdline="$(tr '\0' ' ' < "/proc/$pid/cmdline") "
  [[ $cmdline == *"$dir"[/\ ]* ]] || return 1
  echo "$pid"
}

# Pids of this cluster's slurmstepd processes (they keep slurmd's cwd and log file, both
# inside DIR) and all their descendants (the job tasks).
step_pids() {
  local dir=$1 p f roots=()
  for p in /proc/[0-9]*; do
    [ "$(cat "$p/comm" 2>/dev/null)" = slurmstepd ] || continue
    for f in "$p/cwd" "$p"/fd/*; do
      if [[ $(readlink "$f" 2>/dev/null) == "$dir"/* ]]; then
        roots+=("${p#/proc/}")
        break
      fi
    done
  done
  [ "${#roots[@]}" -gt 0 ] || return 0
  ps -e -o pid=,ppid= | awk -v roots="${roots[*]}" '
    BEGIN { n = split(roots, r, " "); for (i = 1; i <= n; i++) keep[r[i]] = 1 }
    { parent[$1] = $2; order[NR] = $1 }
    END {
      do { changed = 0
        for (i = 1; i <= NR; i++) { p = order[i]
          if (!(p in keep) && (parent[p] in keep)) { keep[p] = 1; changed = 1 } }
      } while (changed)
      for (p in keep) print p
    }'
}

# SIGTERM, then SIGKILL whatever is left after a few seconds; waits until all have exited.
KILLED=()
kill_and_wait() {
  local pids=("$@") p alive i
  [ "${#pids[@]}" -gt 0 ] || return 0
  KILLED+=("${pids[@]}")
  kill -TERM "${pids[@]}" 2>/dev/null || true
  for i in $(seq 1 50); do
    alive=()
    for p in "${pids[@]}"; do
      # A zombie has exited; only its parent can reap it.
      if [ -e "/proc/$p" ] && ! grep -q '^State:.*Z' "/proc/$p/status" 2>/dev/null; then
        alive+=("$p")
      fi
    done
    [ "${#alive[@]}" -gt 0 ] || return 0
    if [ "$i" -eq 30 ]; then kill -KILL "${alive[@]}" 2>/dev/null || true; fi
    sleep 0.1
  done
  log "warning: processes ${alive[*]} did not exit"
}

# The daemons are orphans, reaped by init; some inits (e.g. in VMs) do that lazily, so wait a
# little for the zombies to go too, so that a `pgrep slurm` right after stop comes back empty.
wait_reaped() {
  local p i left
  for i in $(seq 1 50); do
    left=0
    for p in "${KILLED[@]}"; do
      [ ! -e "/proc/$p" ] || left=1
    done
    [ "$left" = 1 ] || return 0
    sleep 0.1
  done
}

# Unused TCP port below the ephemeral range (so no outgoing connection can take it later).
pick_port() {
  local low used port
  low=$(awk '{print $1}' /proc/sys/net/ipv4/ip_local_port_range 2>/dev/null || echo 32768)
  used=" $(ss -Htan | awk '{n = split($4, a, ":"); printf "%s ", a[n]}') $* "
  while :; do
    port=$((10000 + RANDOM % (low - 10000)))
    [[ $used == *" $port "* ]] || break
  done
  echo "$port"
}

port_listening() {
  ss -Hltn "sport = :$1" | grep -q .
}

start_munged() {
  local dir=$1
  # The key is private to this cluster, so nothing outside it can forge credentials for it.
  if command -v mungekey > /dev/null; then
    mungekey -c -k "$dir/munge.key"
  else
    dd if=/dev/urandom of="$dir/munge.key" bs=1024 count=1 status=none
  fi
  chmod 0400 "$dir/munge.key"
  mkdir -m 0755 "$dir/munge"
  local args=(--key-file="$dir/munge.key" --socket="$dir/munge/munge.socket.2"
    --pid-file="$dir/munged.pid" --log-file="$dir/log/munged.log" --seed-file="$dir/munged.seed")
  # munged is picky about file ownership/permissions; --force relaxes that if it refuses.
  munged "${args[@]}" < /dev/null >> "$dir/log/munged.out" 2>&1 9>&- \
    || munged --force "${args[@]}" < /dev/null >> "$dir/log/munged.out" 2>&1 9>&- \
    || die "munged failed to start"
  local i
  for i in $(seq 1 50); do
    [ -S "$dir/munge/munge.socket.2" ] && return 0
    sleep 0.1
  done
  die "munged did not create its socket"
}

write_conf() {
  local dir=$1 ctld_port=$2 slurmd_port=$3 host=$4 cluster=$5 hw cpus mem
  # Describe the node as slurmd itself sees it, so it registers without being drained.
  hw=$(slurmd -C 2> /dev/null | head -n 1 || true)
  cpus=$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<< "$hw")
  mem=$(sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' <<< "$hw")
  [ -n "$cpus" ] || cpus=$(nproc)
  [ -n "$mem" ] || mem=$(awk '/MemTotal/ {print int($2 / 1024)}' /proc/meminfo)
  local topo
  topo=$(grep -o 'Boards=[0-9]* SocketsPerBoard=[0-9]* CoresPerSocket=[0-9]* ThreadsPerCore=[0-9]*' \
    <<< "$hw" || true)
  : > "$dir/plugstack.conf"  # keep the system's SPANK plugins out
  cat > "$dir/slurm.conf" << EOF
# Throwaway test cluster written by scripts/slurm_test_cluster.sh; removed by its stop.
ClusterName=$cluster
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
# Bind to the configured addresses (127.0.0.1) instead of INADDR_ANY.
CommunicationParameters=NoCtldInAddrAny,NoInAddrAny
SlurmUser=$(id -un)
AuthType=auth/munge
AuthInfo=socket=$dir/munge/munge.socket.2
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
PlugStackConfig=$dir/plugstack.conf
MailProg=/bin/true
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
# Allocate single CPUs (several 1-CPU tasks at once) and track memory; jobs that ask for no
# memory get an even share per CPU instead of the whole node.
SelectTypeParameters=CR_CPU_Memory
DefMemPerCPU=$((mem / cpus))
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$dir/jobcomp.txt
ReturnToService=2
# Short timeouts so startup, failure detection and cancellation are quick.
SlurmctldTimeout=30
SlurmdTimeout=30
MessageTimeout=10
TCPTimeout=2
BatchStartTimeout=10
InactiveLimit=0
KillWait=5
Waittime=0
# Start batch jobs at submit time instead of batching submissions for up to 3 s.
SchedulerParameters=batch_sched_delay=0
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus $topo RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
}

show_logs() {
  local dir=$1 f
  for f in "$dir"/log/*; do
    [ -s "$f" ] || continue
    echo "----- $f (last 30 lines) -----" >&2
    tail -n 30 "$f" >&2
  done
}

# Fails fast when a daemon has already died (it wrote its pid file and exited).
check_alive() {
  local name
  for name in munged slurmctld slurmd; do
    if [ -e "$1/$name.pid" ] && ! owned_pid "$1" "$name" > /dev/null; then
      die "$name exited during startup"
    fi
  done
}

node_state() {
  SLURM_CONF="$1/slurm.conf" timeout 10 sinfo -h -N -o '%t' 2> /dev/null | head -n 1
}

cmd_start() {
  require_binaries
  local dir
  if [ $# -ge 1 ]; then
    dir=$(abspath "$1")
    mkdir -p "$dir"
    [ -z "$(ls -A "$dir")" ] || die "$dir is not empty"
  else
    dir=$(mktemp -d /tmp/facemvs-slurm.XXXXXX)
  fi
  dir=$(cd "$dir" && pwd -P)
  touch "$dir/$MARKER"
  chmod 0755 "$dir"  # job steps read the spool and the munge socket
  mkdir -p "$dir/state" "$dir/spool" "$dir/log"
  local t0=$SECONDS ok=0 i
  # On any failure (or interruption): show the logs and leave nothing running.
  trap '[ "$ok" = 1 ] || { show_logs "$dir"; cmd_stop "$dir"; }' EXIT
  trap 'exit 1' INT TERM HUP

  # The watchdog comes first, so even a start killed half-way is cleaned up after the TTL.
  local ttl=${FACEMVS_SLURM_TTL:-3600}
  [[ $ttl =~ ^[0-9]+$ ]] || die "FACEMVS_SLURM_TTL must be a number of seconds, not '$ttl'"
  setsid nohup "$SELF" _watchdog "$dir" "$ttl" < /dev/null >> "$dir/log/watchdog.log" 2>&1 &
  for i in $(seq 1 50); do
    owned_pid "$dir" watchdog > /dev/null && break
    sleep 0.1
  done

  start_munged "$dir"

  local host cluster ctld_port slurmd_port
  host=$(hostname -s)
  # Distinct per directory, so state and job records of two clusters never mix.
  cluster=$(basename "$dir" | tr '[:upper:]' '[:lower:]' | tr -c 'a-z0-9\n' '_')
  # Read-only, so a lock file left by another user still works.
  { : >> "$PORT_LOCK"; } 2> /dev/null || true
  exec 9< "$PORT_LOCK"
  flock 9
  ctld_port=$(pick_port)
  slurmd_port=$(pick_port "$ctld_port")
  write_conf "$dir" "$ctld_port" "$slurmd_port" "$host" "$cluster"

  # -i: ignore (nonexistent) saved state; both daemonise and write their pid files.
  slurmctld -i -f "$dir/slurm.conf" < /dev/null >> "$dir/log/slurmctld.out" 2>&1 9>&- \
    || die "slurmctld failed to start"
  slurmd -c -f "$dir/slurm.conf" -N "$host" \
    < /dev/null >> "$dir/log/slurmd.out" 2>&1 9>&- || die "slurmd failed to start"
  until port_listening "$ctld_port" && port_listening "$slurmd_port"; do
    check_alive "$dir"
    [ $((SECONDS - t0)) -lt "$START_TIMEOUT" ] \
      || die "daemons not listening on 127.0.0.1:$ctld_port/$slurmd_port after ${START_TIMEOUT}s"
    sleep 0.1
  done
  flock -u 9
  exec 9>&-

  local state=""
  while :; do
    state=$(node_state "$dir" || true)
    [ "$state" != idle ] || break
    check_alive "$dir"
    [ $((SECONDS - t0)) -lt "$START_TIMEOUT" ] \
      || die "node not idle after ${START_TIMEOUT}s (state '${state}')"
    sleep 0.2
  done

  ok=1
  trap - EXIT INT TERM HUP
  log "cluster up in $((SECONDS - t0))s: $dir (slurmctld 127.0.0.1:$ctld_port," \
    "slurmd 127.0.0.1:$slurmd_port, stops itself after ${ttl}s)"
  printf 'export SLURM_CONF=%q\n' "$dir/slurm.conf"
}

# Runs detached (own session): sleeps for the TTL, then becomes `stop DIR`.
cmd_watchdog() {
  local dir=$1 ttl=$2
  echo $$ > "$dir/watchdog.pid"
  sleep "$ttl"
  log "TTL of ${ttl}s reached, stopping $dir"
  exec "$SELF" stop "$dir"
}

cmd_stop() {
  local dir pid i
  dir=$(abspath "$1")
  [ -d "$dir" ] || return 0
  dir=$(cd "$dir" && pwd -P)
  [ -e "$dir/$MARKER" ] || die "$dir was not made by $0; not touching it"
  # The watchdog's whole process group (it and its sleep), unless it is what runs this stop.
  if pid=$(owned_pid "$dir" watchdog) && [ "$pid" != $$ ]; then
    kill -TERM -- "-$pid" 2>/dev/null || kill -TERM "$pid" 2>/dev/null || true
    kill_and_wait "$pid"
  fi
  # Cancel jobs first so their tasks get the usual SIGTERM/KillWait treatment.
  if [ -e "$dir/slurm.conf" ] && owned_pid "$dir" slurmctld > /dev/null; then
    export SLURM_CONF="$dir/slurm.conf"
    if timeout 10 scancel --user="$(id -un)" 2> /dev/null; then
      for i in $(seq 1 50); do
        [ -z "$(timeout 10 squeue -h -o %i 2> /dev/null)" ] && break
        sleep 0.2
      done
    fi
  fi
  if pid=$(owned_pid "$dir" slurmd); then kill_and_wait "$pid"; fi
  # Steps and tasks outliving slurmd (cancel timed out, or slurmctld was gone).
  # shellcheck disable=SC2046
  kill_and_wait $(step_pids "$dir")
  if pid=$(owned_pid "$dir" slurmctld); then kill_and_wait "$pid"; fi
  if pid=$(owned_pid "$dir" munged); then kill_and_wait "$pid"; fi
  rm -rf -- "$dir"
  [ "${#KILLED[@]}" -eq 0 ] || wait_reaped
  log "stopped and removed $dir"
}

cmd_status() {
  local dir
  dir=$(abspath "$1")
  [ -e "$dir/slurm.conf" ] || exit 1
  SLURM_CONF="$dir/slurm.conf" timeout 10 sinfo -h > /dev/null 2>&1
}

[ $# -ge 1 ] || usage
cmd=$1
shift
case $cmd in
  start) [ $# -le 1 ] || usage; cmd_start "$@" ;;
  stop) [ $# -eq 1 ] || usage; cmd_stop "$1" ;;
  status) [ $# -eq 1 ] || usage; cmd_status "$1" ;;
  _watchdog) [ $# -eq 2 ] || usage; cmd_watchdog "$@" ;;
  *) usage ;;
esac

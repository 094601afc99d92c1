#!/usr/bin/env bash
# Runs a study as a real Slurm job array on a one-node Slurm started on 127.0.0.1 from
# Debian's packages (slurm-wlm, munge), merges the shards with studies/slurm/merge.sbatch
# and checks the result is byte-identical to an unsharded run. Needs root (munge key,
# SlurmUser=root) and a release build of mc-study. Exits non-zero on any failure.
set -euo pipefail
cd "$(dirname "$0")/../.."
# The binary: $MC_STUDY_BIN, else the ci-profile build (what .ci/run's tests built), else release.
BIN=${MC_STUDY_BIN:-}
for b in "$(pwd)/target/ci/mc-study" "$(pwd)/target/release/mc-study"; do
  [ -z "$BIN" ] && [ -x "$b" ] && BIN=$b
done
[ -n "$BIN" ] && [ -x "$BIN" ] || { echo "build mc-study first (cargo build --release)" >&2; exit 1; }
command -v slurmctld >/dev/null || { echo "slurm-wlm is not installed (apt-get install -y slurm-wlm munge)" >&2; exit 1; }
W=$(mktemp -d /tmp/mc-slurm.XXXXXX)
cleanup() {
  SLURM_CONF="$W/slurm.conf" scontrol shutdown >/dev/null 2>&1 || true
  sleep 0.5
  pkill -9 -f "$W/slurm.conf" || true
  [ -f "$W/munge-run/munged.pid" ] && kill "$(cat "$W/munge-run/munged.pid")" 2>/dev/null || true
}
trap cleanup EXIT
# munge with a key of its own
dd if=/dev/urandom of="$W/munge.key" bs=1024 count=1 status=none
chmod 400 "$W/munge.key"
mkdir -p "$W/munge-run" "$W/munge-log" "$W/state" "$W/spool" "$W/results"
munged --socket="$W/munge-run/munge.socket" --key-file="$W/munge.key" --pid-file="$W/munge-run/munged.pid" --log-file="$W/munge-log/munged.log" --seed-file="$W/munge-run/seed" --force
export MUNGE_SOCKET="$W/munge-run/munge.socket"
HOST=$(hostname -s)
# Ports of our own, away from a Slurm that may run here already.
PORT=$((40000 + $$ % 10000 * 2))
CPUS=$(nproc)
cat > "$W/slurm.conf" <<CONF
ClusterName=mc
SlurmctldHost=$HOST(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$W/munge-run/munge.socket
CryptoType=crypto/munge
ProctrackType=proctrack/pgid
TaskPlugin=task/none
StateSaveLocation=$W/state
SlurmdSpoolDir=$W/spool
SlurmctldPidFile=$W/slurmctld.pid
SlurmdPidFile=$W/slurmd.pid
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
SchedulerType=sched/builtin
SelectType=select/cons_tres
ReturnToService=2
MpiDefault=none
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$CPUS State=UNKNOWN
PartitionName=main Nodes=$HOST Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF
export SLURM_CONF="$W/slurm.conf"
slurmctld -f "$W/slurm.conf" -L "$W/slurmctld.log"
slurmd -f "$W/slurm.conf" -L "$W/slurmd.log"
for _ in $(seq 100); do sinfo -h -o %T 2>/dev/null | grep -qE "idle|mixed" && break; sleep 0.2; done
sinfo -h -o %T | grep -qE "idle|mixed" || { echo "slurm did not come up:" >&2; tail -20 "$W/slurmctld.log" "$W/slurmd.log" >&2; exit 1; }
# The study, small, and its unsharded reference.
cat > "$W/sl.toml" <<TOML
[study]
name = "sl"
seed = 9
samples = 6
[sim]
duration = 0.5
[sweep]
"plant.delay" = [0.02, 0.05]
[random]
"plant.alpha" = { dist = "uniform", min = 0.0, max = 0.003 }
TOML
"$BIN" run "$W/sl.toml" --out "$W/full" >/dev/null 2>&1
cd "$W"
mkdir -p results
jid=$(STUDY="$W/sl.toml" MC_STUDY="$BIN" sbatch --parsable --array=1-4 --cpus-per-task=1 "$OLDPWD/studies/slurm/array.sbatch")
STUDY="$W/sl.toml" MC_STUDY="$BIN" sbatch --wait --dependency=afterok:"$jid" "$OLDPWD/studies/slurm/merge.sbatch" >/dev/null
ls results >/dev/null
for f in results/slurm-*.out; do grep -q "error" "$f" && { echo "$f:"; cat "$f"; } >&2; done
cmp "$W/full/instances.csv" "$W/results/sl/instances.csv"
cmp "$W/full/cells.csv" "$W/results/sl/cells.csv"
echo "slurm: 4 array tasks merged, identical to the unsharded run"

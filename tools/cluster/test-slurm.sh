#!/usr/bin/env bash
# The factory's Slurm array job on a real Slurm: a single-node cluster (slurmctld, slurmd,
# munge from the distribution's packages, installed when missing), `slurm-build.sh`
# submitted with `sbatch --array=0-3`, one task cancelled midway (`scancel JOB_I`) and
# resubmitted alone, then the store compared byte for byte with the single-process build.
#   bash tools/cluster/test-slurm.sh [CONFIG] [WORK]
# CONFIG defaults to 480 box rooms of 128 x 96 in shards of 4 frames (120 shards, 30 a task:
# long enough to cancel a task midway), WORK to a new temporary folder. Needs root (the daemons, apt-get); about 2-3 minutes on 2
# cores after the binary is built. PCMF_BIN names the binary (default: target/release/pcmf,
# built when missing). Not part of the test suite: it starts system daemons.
set -euo pipefail
cd "$(dirname "$0")/../.."
repo="$PWD"
work="${2:-$(mktemp -d /tmp/pcmf-slurm.XXXXXX)}"
mkdir -p "$work"
work="$(realpath "$work")"
if [ -n "${1:-}" ]; then
  config="$(realpath "$1")"
else
  config="$work/boxrooms.toml"
  printf 'frames_per_shard = 4\n[[sources]]\nkind = "boxrooms"\ncount = 480\nwidth = 128\nheight = 96\n' > "$config"
fi
pcmf="${PCMF_BIN:-$repo/target/release/pcmf}"
[ -x "$pcmf" ] || cargo build --release --quiet
pcmf="$(realpath "$pcmf")"
log() { echo "test-slurm: $*" >&2; }

# 1. The packages (idempotent).
if ! command -v slurmctld > /dev/null || ! command -v slurmd > /dev/null || ! command -v sbatch > /dev/null || ! command -v munged > /dev/null; then
  log "installing slurmctld, slurmd, slurm-client and munge"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends slurmctld slurmd slurm-client munge > "$work/apt.log"
fi

# 2. munge (a key comes with the package) and a one-node cluster whose state lives in $work.
mkdir -p /run/munge
munge -n 2> /dev/null | unmunge > /dev/null 2>&1 || munged --force 2> /dev/null || true
for _ in $(seq 50); do munge -n 2> /dev/null | unmunge > /dev/null 2>&1 && break; sleep 0.1; done
munge -n | unmunge > /dev/null || { log "munge does not answer"; exit 1; }
host="$(hostname -s)"
cpus="$(nproc)"
mem_mb="$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)"
mkdir -p "$work/state" "$work/spool" "$work/logs"
conf="$work/slurm.conf"
cat > "$conf" <<EOF
ClusterName=pcmf-test
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/logs/slurmctld.log
SlurmdLogFile=$work/logs/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
ReturnToService=2
SchedulerType=sched/backfill
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
NodeName=$host CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
EOF
export SLURM_CONF="$conf"
cleanup() {
  scancel --quiet --user=root 2> /dev/null || true
  [ -f "$work/slurmd.pid" ] && kill "$(cat "$work/slurmd.pid")" 2> /dev/null || true
  [ -f "$work/slurmctld.pid" ] && kill "$(cat "$work/slurmctld.pid")" 2> /dev/null || true
}
trap cleanup EXIT
slurmctld -f "$conf"
slurmd -f "$conf"
for _ in $(seq 60); do
  sinfo -h -N -o '%T' 2> /dev/null | grep -qE '^(idle|mixed|allocated)' && break
  sleep 1
done
sinfo -h -N -o '%N %T %c' | grep -qE 'idle|mixed' || { log "the node did not come up: $(sinfo -h -N 2>&1)"; cat "$work/logs/slurmd.log" >&2; exit 1; }
log "cluster up: $(sinfo -h -N -o '%N %T, %c CPUs')"

# 3. The reference: the same config built by one process.
log "single-process build"
"$pcmf" build --config "$config" --out "$work/single.zarr" > /dev/null

# 4. The array job: 4 tasks of one CPU each (so all four run at once on a small node).
store="$work/array.zarr"
submit() { # ARRAY -> job id
  sbatch --parsable --array="$1" --cpus-per-task=1 --mem=1G --time=30:00 --chdir="$work" \
    --output="$work/logs/task-%A_%a.log" --export=ALL,PCMF_BIN="$pcmf",PCMF_PARTS=4 \
    "$repo/tools/cluster/slurm-build.sh" "$config" "$store"
}
start=$(date +%s)
job="$(submit 0-3)"
log "submitted array job $job (tasks 0-3)"
# Cancel task 2 once it has finished two of its shards (shard g is part g mod 4's).
victim="${job}_2"
done_of_2() { find "$store/shards/done/c" -maxdepth 1 -type f -printf '%f\n' 2> /dev/null | awk '$1 % 4 == 2' | wc -l; }
for _ in $(seq 3000); do
  state="$(squeue -h -j "$victim" -o '%T' 2> /dev/null || true)"
  if [ "$state" = RUNNING ] && [ "$(done_of_2)" -ge 2 ]; then break; fi
  [ -z "$state" ] && break
  sleep 0.05
done
state="$(squeue -h -j "$victim" -o '%T' 2> /dev/null || true)"
cancelled=no
if [ "$state" = RUNNING ]; then
  scancel "$victim"
  cancelled=yes
  log "cancelled $victim while it ran, with $(done_of_2) of its 30 shards done"
else
  log "task 2 was no longer running when its turn came ($state); nothing cancelled"
fi
while [ -n "$(squeue -h -j "$job" 2> /dev/null)" ]; do sleep 1; done
log "array job finished; task 2: $(scontrol show job "$victim" -o 2> /dev/null | grep -o 'JobState=[A-Z_]*' || echo 'no record')"
if [ "$cancelled" = yes ]; then
  # 5. Resubmit the cancelled task alone: it redoes only its unfinished shards.
  again="$(submit 2)"
  log "resubmitted task 2 as job $again"
  while [ -n "$(squeue -h -j "$again" 2> /dev/null)" ]; do sleep 1; done
  redo="$(grep -ao 'shards: .* written' "$work/logs/task-${again}_2.log" || true)"
  log "the resubmitted task: $redo"
  grep -q ' already done, [1-9][0-9]* written' <<< "$redo" || { log "FAILED: the resubmitted task did not finish the cancelled part's remaining shards"; exit 1; }
fi
log "array build took $(( $(date +%s) - start )) s"

# 6. The store of the array job equals the single-process store, byte for byte.
if diff -r "$work/single.zarr" "$store" > "$work/diff.txt"; then
  log "OK: the Slurm array store equals the single-process store ($(find "$store" -type f | wc -l) files)"
else
  log "FAILED: the stores differ (first lines of $work/diff.txt):"
  head -20 "$work/diff.txt" >&2
  exit 1
fi

#!/usr/bin/env bash
# The factory as a Slurm array job: task I of N builds `pcmf build --part I/N` into one store
# on a shared file system; parts may run in any order, at once or not, and a failed or
# killed task is simply resubmitted (it redoes only its unfinished shards).
#   sbatch --array=0-$((N-1)) tools/cluster/slurm-build.sh CONFIG OUT
# N is the array's size (SLURM_ARRAY_TASK_COUNT); override with PCMF_PARTS. Each task uses
# the cores Slurm gives it (SLURM_CPUS_PER_TASK). The task that finds the store complete
# prints its counts (`pcmf inspect`).
#SBATCH --job-name=pcmf-build
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=12:00:00
#SBATCH --output=pcmf-build-%A_%a.log
set -euo pipefail
config="${1:?usage: slurm-build.sh CONFIG OUT}"
out="${2:?usage: slurm-build.sh CONFIG OUT}"
part="${SLURM_ARRAY_TASK_ID:?not in a Slurm array job (submit with sbatch --array=0-(N-1))}"
parts="${PCMF_PARTS:-${SLURM_ARRAY_TASK_COUNT:?}}"
here="$(dirname "$0")"
if [ ! -f "$here/build-part.sh" ]; then
  # Slurm runs a copy of this script from its spool folder: the original is the job's command.
  cmd="$(scontrol show job "${SLURM_JOB_ID:?}" -o 2> /dev/null | grep -o 'Command=[^ ]*' | head -n 1 | cut -d= -f2-)"
  here="$(dirname "${cmd:-${SLURM_SUBMIT_DIR:-.}/tools/cluster/slurm-build.sh}")"
fi
exec bash "$here/build-part.sh" "$config" "$out" "$part" "$parts" "${SLURM_CPUS_PER_TASK:-}"

#!/bin/bash
# Run a study as a Slurm job array: each array task runs one shard, chosen by Slurm's
# SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_MIN / SLURM_ARRAY_TASK_COUNT.
#
#   STUDY=studies/gain_delay.toml sbatch --array=0-15 studies/slurm/array.sbatch
#   # then, once all tasks are done (or chain it: see merge.sbatch):
#   STUDY=studies/gain_delay.toml sbatch --dependency=afterok:<jobid> studies/slurm/merge.sbatch
#
# Every shard writes results/<name>.shard-K-of-N/; shards are a deterministic partition
# of the instances (instance i goes to shard i mod N), so any number of tasks gives the
# same merged result.
#SBATCH --job-name=mc-study
#SBATCH --cpus-per-task=8
#SBATCH --output=results/slurm-%A_%a.out
set -euo pipefail
: "${STUDY:?set STUDY to the study file}"
MC_STUDY=${MC_STUDY:-mc-study}
"$MC_STUDY" run "$STUDY" --shard slurm --threads "${SLURM_CPUS_PER_TASK:-0}" --force

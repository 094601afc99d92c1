#!/bin/bash
# Merge the shards of a study run by array.sbatch into results/<name>/, checking that
# they come from the same study and cover every instance exactly once.
#
#   STUDY=studies/gain_delay.toml sbatch --dependency=afterok:<array jobid> studies/slurm/merge.sbatch
#SBATCH --job-name=mc-study-merge
#SBATCH --output=results/slurm-merge-%j.out
set -euo pipefail
: "${STUDY:?set STUDY to the study file}"
MC_STUDY=${MC_STUDY:-mc-study}
NAME=$(sed -n 's/^name *= *"\(.*\)"/\1/p' "$STUDY" | head -n 1)
"$MC_STUDY" merge results/"$NAME".shard-*-of-* --out results/"$NAME" --force

#!/bin/bash
# A sweep across a Slurm cluster: a job array of 8 tasks, each running one
# shard (`--shard auto` takes the index from SLURM_ARRAY_TASK_ID, counted
# from SLURM_ARRAY_TASK_MIN, and the count from SLURM_ARRAY_TASK_COUNT).
# Results go to one folder per task on a shared file system; then merge:
#   sbatch --dependency=afterok:JOBID --wrap \
#     'sledge-bench sweep campaigns/sweep-product.toml --merge results/shard-*'
#
# sbatch docs/cluster/sweep-array.sbatch   (from the repository's root)
#SBATCH --job-name=sledge-sweep
#SBATCH --array=0-7
#SBATCH --cpus-per-task=2
#SBATCH --mem=1G
#SBATCH --output=results/slurm-%A_%a.log
set -euo pipefail
exec sledge-bench sweep campaigns/sweep-product.toml \
  --shard auto --threads "${SLURM_CPUS_PER_TASK:-2}" --worst 0 \
  --out "results/shard-${SLURM_ARRAY_TASK_ID}"

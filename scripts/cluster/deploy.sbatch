#!/bin/bash
#SBATCH --job-name=penn-deploy
#SBATCH --cpus-per-task=2
#SBATCH --time=24:00:00
#SBATCH --requeue
# Array task I of N runs shard I/N of the deploy cells. A task killed at its time limit and
# requeued continues where it stopped (--resume); a duplicate of a running task waits for it and
# then finds its cells done (--wait); a missing shared folder is an error.
set -euo pipefail
: "${EXP:?set EXP to the experiments binary}" "${OUT:?set OUT to the shared results folder}"
shared=$(dirname "$OUT")
[ -d "$shared" ] || { echo "error: shared folder $shared is missing on $(hostname)" >&2; exit 2; }
"$EXP" deploy --preset "${PRESET:-paper}" ${CONFIG:-} --out "$OUT" --quiet --resume --wait \
    --shard "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT"

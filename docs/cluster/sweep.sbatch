#!/bin/bash
# A direx sweep as a Slurm job array, and the merge as a job that waits for it.
#
#   bash docs/cluster/sweep.sbatch        # submits the array and the merge job
#
# Every array task runs one shard (`--shard auto` reads SLURM_ARRAY_TASK_ID and
# SLURM_ARRAY_TASK_COUNT) and writes its partial.json under $PARTS; the merge job starts once
# every task has succeeded (afterok) and writes the table, results.json and the figures to
# $OUT exactly as the unsharded `direx sweep` would. `direx` must be on PATH on the nodes
# (e.g. `cargo install --path .`), and $PARTS must be on a file system they share.
#SBATCH --job-name=direx-sweep
#SBATCH --cpus-per-task=2
#SBATCH --time=00:10:00
#SBATCH --output=direx-sweep-%A_%a.log
set -euo pipefail

SHARDS=${SHARDS:-4}
PARTS=${PARTS:-$PWD/out/sweep-parts}
OUT=${OUT:-$PWD/out/sweep}
SWEEP=(sweep viapoint --learner pi2 --grid sigma=5,10,20,40 --grid n_best=3,5,10
       --series 15 --iterations 100 --at 10,100)

if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
  mkdir -p "$PARTS"
  array=$(sbatch --parsable --array=0-$((SHARDS - 1)) \
    --export=ALL,SHARDS="$SHARDS",PARTS="$PARTS",OUT="$OUT" "$0")
  parts=()
  for ((i = 0; i < SHARDS; i++)); do parts+=("$PARTS/$i"); done
  sbatch --parsable --dependency=afterok:"$array" --job-name=direx-merge \
    --output=direx-merge-%j.log --wrap "direx merge $OUT ${parts[*]}"
  exit 0
fi

direx "${SWEEP[@]}" --shard auto --threads "${SLURM_CPUS_PER_TASK:-1}" \
  --out "$PARTS/$SLURM_ARRAY_TASK_ID"

#!/bin/bash
# Joins the parts that sweep.sbatch's array tasks wrote: submit it to start
# after the whole array has succeeded.
#
#   sbatch --parsable --dependency=afterok:<array job id> scripts/slurm/merge.sbatch
#
# Environment (as for sweep.sbatch, which see):
#   DRIVELINE   the binary (default: driveline on PATH)
#   SWEEP_DIR   holds parts/1..N; the whole sweep goes to $SWEEP_DIR/merged
#               (sweep.csv, sweep.json, plots). Default: sweep.
# `driveline sweep merge` refuses a missing, repeated or foreign part, so a
# stale part in SWEEP_DIR fails the merge rather than changing its table.
# Log: driveline-merge-<jobid>.out in the submit directory.
#SBATCH --job-name=driveline-merge
#SBATCH --output=%x-%j.out
#SBATCH --kill-on-invalid-dep=yes
set -euo pipefail

driveline=${DRIVELINE:-driveline}
sweep_dir=${SWEEP_DIR:-sweep}
shopt -s nullglob
parts=("$sweep_dir"/parts/*)
if ((${#parts[@]} == 0)); then
    echo "merge.sbatch: no parts in $sweep_dir/parts" >&2
    exit 2
fi
echo "merge.sbatch: job $SLURM_JOB_ID merging ${#parts[@]} parts of $sweep_dir," \
    "start $(date -u +%FT%T.%3NZ)"
"$driveline" sweep merge "${parts[@]}" --out "$sweep_dir/merged"

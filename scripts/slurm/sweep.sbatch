#!/bin/bash
# One shard of a `driveline sweep` per task of a Slurm array job; merge.sbatch
# joins the parts once every task has succeeded. tests/slurm_sweep.rs runs
# exactly this (docs/calibration.md, "Shards and merge").
#
#   jid=$(sbatch --parsable --array=1-N [--cpus-per-task=C] \
#         scripts/slurm/sweep.sbatch SWEEP_ARGS...)
#   sbatch --parsable --dependency=afterok:$jid scripts/slurm/merge.sbatch
#
# SWEEP_ARGS: those of `driveline sweep` but --shard and --out, e.g.
#   --config hil-configs/paper/baseline.toml \
#   --param scenario.tip.rise_rate_nm_per_s=500:20000:40
# Task K of the array runs shard K/N into $SWEEP_DIR/parts/K; --array must be
# 1-N without gaps or steps (a throttle such as 1-16%4 is fine).
#
# Environment (sbatch hands the submitter's to the job):
#   DRIVELINE   the binary (default: driveline on PATH)
#   SWEEP_DIR   where parts/ (and merge.sbatch's merged/) go (default: sweep);
#               relative paths are from the submit directory, which should be
#               shared by the nodes. Start each sweep with an empty one.
# Logs: driveline-sweep-<jobid>_<task>.out in the submit directory.
#SBATCH --job-name=driveline-sweep
#SBATCH --output=%x-%A_%a.out
set -euo pipefail

driveline=${DRIVELINE:-driveline}
sweep_dir=${SWEEP_DIR:-sweep}
k=${SLURM_ARRAY_TASK_ID:?run this with sbatch --array=1-N}
n=${SLURM_ARRAY_TASK_COUNT:?run this with sbatch --array=1-N}
# Shards are numbered 1..N; any other numbering would leave points out or
# run them twice, which the merge would only find afterwards.
if ((SLURM_ARRAY_TASK_MIN != 1 || SLURM_ARRAY_TASK_MAX != n)); then
    echo "sweep.sbatch: --array must be 1-N without gaps; got" \
        "${SLURM_ARRAY_TASK_MIN}-${SLURM_ARRAY_TASK_MAX} with $n tasks" >&2
    exit 2
fi
# Without a CPU-binding task plugin a task sees all of the node's cores, and
# every task sharing the node would start a thread per core; size the sweep's
# thread pool (rayon) from what Slurm allocated instead.
if [[ -z ${RAYON_NUM_THREADS:-} && -n ${SLURM_CPUS_ON_NODE:-} ]]; then
    export RAYON_NUM_THREADS=$SLURM_CPUS_ON_NODE
fi

out=$sweep_dir/parts/$k
echo "sweep.sbatch: job $SLURM_ARRAY_JOB_ID task $k/$n on $(hostname -s)," \
    "${RAYON_NUM_THREADS:-all} threads, start $(date -u +%FT%T.%3NZ)"
"$driveline" sweep "$@" --shard "$k/$n" --out "$out"
echo "sweep.sbatch: task $k/$n done $(date -u +%FT%T.%3NZ)"

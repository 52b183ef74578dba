#!/bin/bash
# Fit a batch manifest as a SLURM array job: array task I runs
#   smartmocap fit --batch MANIFEST --out OUT_ROOT --index I
# i.e. the manifest's I-th entry (0-based), with no code of ours scheduling in between. See docs/BATCH.md.
#
# Usage:
#   sbatch --array=0-$((N - 1)) scripts/slurm_fit.sh MANIFEST OUT_ROOT [more smartmocap fit options]
# where N is the number of entries under the manifest's `sequences:`, e.g.
#   N=$(python -c "import sys, yaml; print(len(yaml.safe_load(open(sys.argv[1]))['sequences']))" manifest.yaml)
#   sbatch --array=0-$((N - 1))%16 scripts/slurm_fit.sh manifest.yaml runs/batch --device cuda
# (`%16`: at most 16 tasks at once). An --array given to sbatch replaces the placeholder below.
#
# Rerunning the same array after a cancellation or a time-out is safe: a task whose entry has a
# complete result.npz + summary.json does nothing, one with saved stages resumes (--resume).
# Each task runs its entry in a child process (python -m smartmocap.batch.child, fitting the resolved
# config OUT_ROOT/<entry out>/fit_task.yaml); its fit log is OUT_ROOT/<entry out>/fit.log. SLURM's
# own output (the one status line per task) goes to the --output file below. Array tasks write no shared file: to get
# OUT_ROOT/batch_summary.json, run `smartmocap fit --batch MANIFEST --out OUT_ROOT` once afterwards
# (it skips the finished entries and refits only the failed or missing ones).
#
# Edit the resources to your cluster (a GPU: uncomment --gres and pass --device cuda).
#SBATCH --job-name=smartmocap-fit
#SBATCH --array=0-0
#SBATCH --cpus-per-task=4
#SBATCH --mem=16G
#SBATCH --time=04:00:00
#SBATCH --output=slurm-%A_%a.out
##SBATCH --gres=gpu:1

set -euo pipefail

if [ $# -lt 2 ]; then
    echo "usage: sbatch --array=0-<entries - 1> $0 MANIFEST OUT_ROOT [smartmocap fit options]" >&2
    exit 2
fi
if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
    echo "error: SLURM_ARRAY_TASK_ID is not set: submit this script with sbatch --array=..." >&2
    exit 2
fi
MANIFEST=$1
OUT_ROOT=$2
shift 2

# one torch thread per allocated core
export OMP_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
export MKL_NUM_THREADS=${OMP_NUM_THREADS}

# SMARTMOCAP: the command to run (default: the installed entry point; e.g. "python -m smartmocap.cli.main")
${SMARTMOCAP:-smartmocap} fit --batch "$MANIFEST" --out "$OUT_ROOT" --index "$SLURM_ARRAY_TASK_ID" --no-progress "$@"

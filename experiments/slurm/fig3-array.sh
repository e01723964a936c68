#!/bin/bash
# The paper's Fig. 3 on a Slurm cluster: a job array of SHARDS shards of the
# (config, seed) jobs, then `psearch merge`.
#
# Submit from any folder (the script submits itself as the array):
#   bash /path/to/psearch/experiments/slurm/fig3-array.sh        # every shard
#   bash /path/to/psearch/experiments/slurm/fig3-array.sh 3      # rerun shard 3 only
# or with sbatch itself, after setting --chdir below to the repository:
#   sbatch /path/to/psearch/experiments/slurm/fig3-array.sh
#   sbatch --array=3 /path/to/psearch/experiments/slurm/fig3-array.sh
# then, once all have finished:
#   target/release/psearch merge out/fig3-slurm/shard-* --out out/fig3
#
# Before: build the binary once (`cargo build --release` in the repository).
# The repository (binary, configs) and out/ must be on storage every compute
# node sees. A shard killed midway keeps the runs it finished: rerunning it
# with the same settings skips them. Settings: SHARDS, SEEDS, OUT, PSEARCH
# (environment variables, read when submitting).
#SBATCH --job-name=psearch-fig3
#SBATCH --cpus-per-task=4
# Used only when submitted with sbatch directly (bash mode passes its own):
#SBATCH --array=1-16
#SBATCH --chdir=/path/to/psearch
#SBATCH --output=out/slurm/%x-%A_%a.out
set -euo pipefail

SHARDS=${SHARDS:-16}     # keep equal to --array=1-16 above
SEEDS=${SEEDS:-200}
OUT=${OUT:-out/fig3-slurm}
PSEARCH=${PSEARCH:-target/release/psearch}

if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
    if [ -n "${SLURM_JOB_ID:-}" ]; then
        echo "fig3-array.sh: this job is not an array task; submit with \`bash fig3-array.sh\` or \`sbatch --array=1-$SHARDS fig3-array.sh\`" >&2
        exit 2
    fi
    # Submitting. Every path below is relative to the repository: the jobs
    # run there (--chdir), wherever this was called from, and log to out/slurm.
    repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
    mkdir -p "$repo/out/slurm"
    exec sbatch --chdir="$repo" --array="${1:-1-$SHARDS}" \
        --output="$repo/out/slurm/%x-%A_%a.out" \
        --export="ALL,SHARDS=$SHARDS,SEEDS=$SEEDS,OUT=$OUT,PSEARCH=$PSEARCH" \
        "$repo/experiments/slurm/fig3-array.sh"
fi

if [ ! -d experiments/fig3 ]; then
    echo "fig3-array.sh: $(pwd) is not the psearch repository; set #SBATCH --chdir in this script to it, or submit with bash" >&2
    exit 2
fi
# One array task: shard SLURM_ARRAY_TASK_ID of SHARDS (the count is SHARDS,
# not the array's size, so a rerun of one shard is the same shard).
exec "$PSEARCH" sweep experiments/fig3/*.toml --seeds "$SEEDS" \
    --threads "${SLURM_CPUS_PER_TASK:-1}" \
    --shard "$SLURM_ARRAY_TASK_ID/$SHARDS" --out "$OUT/shard-$SLURM_ARRAY_TASK_ID"

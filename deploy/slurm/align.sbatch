#!/usr/bin/env bash
#SBATCH --job-name=twolayer-align
# One task of the alignment array (`sbatch --array=1-N`): `twolayer align` takes its block of
# 30-frame chunks (or ALIGN_ARGS' --chunk) from the array index and fits each against the photos
# (Eq. 3), anchored to the run trained on the registration. merge.sbatch joins the shards.
set -euo pipefail
# shellcheck disable=SC2086 # ALIGN_ARGS is a list of flags
"$TWOLAYER" align --run "$WORK/run" --capture "$CAPTURE" --out "$WORK/align/shard-$SLURM_ARRAY_TASK_ID" ${ALIGN_ARGS:-}

#!/usr/bin/env bash
#SBATCH --job-name=twolayer-register
# One task of the registration array (`sbatch --array=1-N`): `twolayer register` takes its shard
# of the capture's frames from SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT (whole chains of
# REGISTER_CONFIG's tracking.chain_frames) and registers it with the shared templates.
# A rerun of a completed task is skipped; merge.sbatch joins the shards.
set -euo pipefail
"$TWOLAYER" register --capture "$CAPTURE" --config "$REGISTER_CONFIG" --templates "$WORK/templates" \
    --out "$WORK/register/shard-$SLURM_ARRAY_TASK_ID"

#!/usr/bin/env bash
#SBATCH --job-name=twolayer-merge
# Joins the shards of STAGE (register or align) in WORK/STAGE/shard-N into WORK/STAGE.merged:
# the same files the unsplit stage writes. A missing, duplicated or foreign shard is named in
# the error and nothing is written. (shard-N.work and shard-N.lock beside them are a task's
# checkpoints and lock, not shards.)
set -euo pipefail
"$TWOLAYER" merge --parts "$WORK/$STAGE"/shard-*[0-9] --out "$WORK/$STAGE.merged"

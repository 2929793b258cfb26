#!/usr/bin/env bash
#SBATCH --job-name=twolayer-train
# Trains the avatar on WORK/DATASET into WORK/RUN (one task, all its CPUs or its GPU); a
# requeued or restarted job resumes from the run's last complete checkpoint (`--resume` starts
# afresh when there is none).
set -euo pipefail
# shellcheck disable=SC2086 # TRAIN_ARGS is a list of flags
"$TWOLAYER" train --config "$TRAIN_CONFIG" --data "$WORK/$DATASET" --run "$WORK/$RUN" --resume ${TRAIN_ARGS:-}

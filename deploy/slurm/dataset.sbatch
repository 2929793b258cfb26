#!/usr/bin/env bash
#SBATCH --job-name=twolayer-dataset
# The UV dataset of a registered sequence: WORK/REGISTERED → WORK/DATASET (one task).
set -euo pipefail
# shellcheck disable=SC2086 # DATASET_ARGS is a list of flags
"$TWOLAYER" dataset --capture "$CAPTURE" --registered "$WORK/$REGISTERED" --out "$WORK/$DATASET" ${DATASET_ARGS:-}

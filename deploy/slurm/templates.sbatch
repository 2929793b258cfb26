#!/usr/bin/env bash
#SBATCH --job-name=twolayer-templates
# The templates every registration shard shares (skeleton, rest shape, clothing and inner-layer
# templates, rim decision): the capture's first TEMPLATE_FRAMES frames registered in one task.
# Environment (submit.sh sets it): TWOLAYER, CAPTURE, WORK, REGISTER_CONFIG, TEMPLATE_FRAMES.
set -euo pipefail
"$TWOLAYER" register --capture "$CAPTURE" --config "$REGISTER_CONFIG" \
    --frames "0..$TEMPLATE_FRAMES" --out "$WORK/templates"

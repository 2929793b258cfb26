#!/usr/bin/env bash
# Submits the whole pipeline to Slurm as jobs chained with --dependency=afterok (docs/scale.md):
#
#   templates → register array (SHARDS tasks) → merge → dataset → train
#             → align array (SHARDS tasks) → merge → dataset of the aligned sequence → retrain
#
#   deploy/slurm/submit.sh CAPTURE WORK [SHARDS]
#
# WORK (a folder every node sees) receives templates/, register/shard-*, register.merged/,
# dataset/, run/, align/shard-*, align.merged/, dataset-aligned/, run-aligned/ and logs/.
# Prints the job ids, one per line as `stage id`; the last is the retraining's.
# Settings, from the environment (defaults in brackets):
#   TWOLAYER         the binary [twolayer on PATH]
#   REGISTER_CONFIG  [configs/register-array.toml]   TEMPLATE_FRAMES [its tracking.chain_frames: 30]
#   TRAIN_CONFIG     [configs/small.toml]            TRAIN_ARGS, DATASET_ARGS, ALIGN_ARGS [none]
#   STAGES           [register train align retrain]  (a prefix of the pipeline: "register" stops
#                    after the merged registration, "register train" after the first training)
#   SBATCH_ARGS      extra sbatch flags for every job (partition, account, time…) [none]
#   CPUS             CPUs per task [1]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
CAPTURE=$(realpath "${1:?usage: submit.sh CAPTURE WORK [SHARDS]}")
mkdir -p "${2:?usage: submit.sh CAPTURE WORK [SHARDS]}/logs"
WORK=$(realpath "$2")
SHARDS=${3:-4}
TWOLAYER=${TWOLAYER:-$(command -v twolayer || true)}
[ -x "$TWOLAYER" ] || { echo "submit.sh: no twolayer binary (set TWOLAYER)" >&2; exit 2; }
REGISTER_CONFIG=${REGISTER_CONFIG:-configs/register-array.toml}
TEMPLATE_FRAMES=${TEMPLATE_FRAMES:-30}
TRAIN_CONFIG=${TRAIN_CONFIG:-configs/small.toml}
STAGES=${STAGES:-register train align retrain}
export TWOLAYER CAPTURE WORK REGISTER_CONFIG TEMPLATE_FRAMES TRAIN_CONFIG TRAIN_ARGS="${TRAIN_ARGS:-}" \
    DATASET_ARGS="${DATASET_ARGS:-}" ALIGN_ARGS="${ALIGN_ARGS:-}"

# submit STAGE SCRIPT DEPENDENCY [sbatch flags…]: prints `STAGE id`, the id also in $last; the
# variables assigned before the call (STAGE=…, DATASET=…) reach the job through --export=ALL.
last=""
submit() {
    local stage=$1 script=$2 after=$3
    shift 3
    local dep=()
    [ -n "$after" ] && dep=(--dependency="afterok:$after")
    local id
    # shellcheck disable=SC2086 # SBATCH_ARGS is a list of flags
    id=$(sbatch --parsable --export=ALL --cpus-per-task="${CPUS:-1}" --output="$WORK/logs/%x-%A_%a.out" \
        "${dep[@]}" ${SBATCH_ARGS:-} "$@" "$here/$script")
    id=${id%%;*}
    echo "$stage $id"
    last=$id
}
has() { [[ " $STAGES " == *" $1 "* ]]; }

has register || { echo "submit.sh: STAGES must start with register" >&2; exit 2; }
submit templates templates.sbatch ""
submit register register.sbatch "$last" --array="1-$SHARDS"
STAGE=register submit register-merge merge.sbatch "$last"
has train || exit 0
REGISTERED=register.merged DATASET=dataset submit dataset dataset.sbatch "$last"
DATASET=dataset RUN=run submit train train.sbatch "$last"
has align || exit 0
submit align align.sbatch "$last" --array="1-$SHARDS"
STAGE=align submit align-merge merge.sbatch "$last"
has retrain || exit 0
REGISTERED=align.merged DATASET=dataset-aligned submit dataset-aligned dataset.sbatch "$last"
DATASET=dataset-aligned RUN=run-aligned submit retrain train.sbatch "$last"

#!/usr/bin/env bash
# The quality pipeline on a longer capture with the demo's held-out frames (BENCHMARKS.md, "the
# quality pipeline", more training frames): CMU 01_01 frames 1..FRAMES+1 (24 cameras at 256²,
# the default synth settings), registered; the dataset at 64² geometry / 256² textures, every
# third camera, **frames 120..150 held out** (the demo's, so the renders score the same frames as
# the 150-frame demo; every other frame trains); then `configs/quality.toml` trained, Eq. 3
# inverse rendering, the temporal CNN, `eval`, and renders of every 5th held-out frame in all 24
# cameras driven by the encoder (trained and fine-tuned) and by pose (the fine-tuned avatar's
# temporal CNN). A stage done before is skipped (OUT/done/STAGE; delete it to redo the stage).
# Usage: scripts/bench-quality-frames.sh [OUT] [FRAMES] [CONFIG]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-quality-frames}
frames=${2:-600}
config=${3:-configs/quality.toml}
B=${TWOLAYER_BIN:-target/release/twolayer}
[ -n "${TWOLAYER_BIN:-}" ] || cargo build --release --locked -q
mkdir -p "$out"
echo "$(lscpu | sed -n 's/^Model name: *//p'), $(nproc) CPUs; commit $(git rev-parse --short HEAD)"
stage() { # name, then the command: skipped when done before ($out/done/NAME), else timed
  local name=$1 t0
  shift
  [ -e "$out/done/$name" ] && return
  t0=$(date +%s)
  "$@"
  mkdir -p "$out/done" && touch "$out/done/$name"
  echo "$name $(($(date +%s) - t0)) s" | tee -a "$out/times.txt"
}
stage synth $B synth --frames "1..$((frames + 1))" --out "$out/capture" --force --quiet
stage register $B register --capture "$out/capture" --out "$out/registered" --force --quiet
stage dataset $B dataset --capture "$out/capture" --registered "$out/registered" --out "$out/dataset" \
  --geometry-size 64 --texture-size 256 --camera-stride 3 --validation-frames 120..150 --force --quiet
stage train $B train --config "$config" --data "$out/dataset" --run "$out/run" --quiet
stage inverse-render $B inverse-render --run "$out/run" --capture "$out/capture" --quiet
stage train-tcn $B train-tcn --run "$out/run/inverse" --quiet
$B eval --run "$out/run/inverse" | tee "$out/eval.txt"
for what in trained:run: fine-tuned:run/inverse: pose-driven:run/inverse:--driver=tcn; do
  IFS=: read -r name run flag <<< "$what"
  $B render --run "$out/$run" --capture "$out/capture" --frames 120..150:5 --cameras all \
    ${flag/=/ } --out "$out/render-$name" --force --quiet | tee "$out/render-$name.txt"
done

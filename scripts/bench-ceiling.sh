#!/usr/bin/env bash
# The ceiling of `twolayer render` (BENCHMARKS.md, "The ceiling"): a 6-frame capture of the demo's
# setting (24 cameras at 256², CMU 01_01 frames 120..126, the demo's held-out stretch), once with
# one colour sample per pixel (the default) and once with 3 × 3 (render.supersample = 3); a run of
# `small` trained 2 iterations only to carry the dataset (its avatar rows are not the point); then
# the ceiling under each renderer setting and texture size, cameras 00, 05, 10, 17.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-ceiling}
B=target/release/twolayer
cargo build --release --locked -q
mkdir -p "$out"
printf '[render]\nsupersample = 3\n' > "$out/ss3.toml"
$B synth --frames 120..126 --out "$out/capture" --force
$B synth --config "$out/ss3.toml" --frames 120..126 --out "$out/capture_ss3" --force
$B dataset --capture "$out/capture" --from-gt --out "$out/dataset" --camera-stride 3 --validation-fraction 0.34 --force
rm -rf "$out/run"
$B train --config configs/small.toml --data "$out/dataset" --run "$out/run" --iterations 2 > /dev/null
row() { # capture, texture size, render flags... (the held-out ceiling of `render --json`)
  local cap=$1 size=$2; shift 2
  $B render --run "$out/run" --capture "$out/$cap" --cameras cam00,cam05,cam10,cam17 --ceiling-size "$size" \
    --no-images --out "$out/render" --force --json "$@" 2>/dev/null |
    python3 -c "import json, sys; c = json.load(sys.stdin)['held_out']['ceiling']; print('| $cap | $size | $* | ceiling %.2f dB, %.4f |' % (c['psnr_db'], c['ssim']))"
}
for size in 64 256 512 2048; do
  row capture "$size"
  row capture "$size" --depth-falloff-mm 1
  row capture "$size" --depth-falloff-mm 1 --no-antialias
done
for ss in 1 3; do
  row capture_ss3 2048 --supersample $ss
  row capture_ss3 2048 --supersample $ss --depth-falloff-mm 1
done

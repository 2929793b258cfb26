#!/usr/bin/env bash
# Pipeline benchmark: frames per second and peak memory of `synth` and `dataset` at the default
# settings, and iterations per second of `train` at configs/small.toml on flex. Prints a Markdown
# table (the numbers in BENCHMARKS.md come from this script). Usage: scripts/bench-pipeline.sh [FRAMES] [ITERATIONS]
set -euo pipefail
cd "$(dirname "$0")/.."
frames=${1:-20}
iters=${2:-20}
cargo build --locked -q
bin=target/debug/twolayer
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# Runs a command, echoing "seconds peak_MB" (VmHWM sampled every 50 ms).
measure() {
  local start end peak=0 v
  start=$(date +%s.%N)
  "$@" >/dev/null 2>&1 &
  local pid=$!
  while kill -0 $pid 2>/dev/null; do
    v=$(awk '/VmHWM/{print $2}' /proc/$pid/status 2>/dev/null || true)
    [ -n "$v" ] && [ "$v" -gt "$peak" ] && peak=$v
    sleep 0.05
  done
  wait $pid
  end=$(date +%s.%N)
  echo "$(echo "$end - $start" | bc) $((peak / 1024))"
}

read -r s_synth m_synth < <(measure $bin synth --out "$work/cap" --frames "0..$frames")
read -r s_ds m_ds < <(measure $bin dataset --capture "$work/cap" --from-gt --out "$work/ds" --camera-stride 3)
read -r s_train m_train < <(measure $bin train --config configs/small.toml --data "$work/ds" --run "$work/run" --iterations "$iters")
mb() { du -sm "$1" | cut -f1; }
echo "| stage | setting | time | rate | disk | peak RSS |"
echo "|---|---|---|---|---|---|"
printf "| synth | %d frames, 24 cameras, 256×256 | %.1f s | %.2f frames/s | %d MB (%.2f MB/frame) | %d MB |\n" "$frames" "$s_synth" "$(echo "$frames / $s_synth" | bc -l)" "$(mb "$work/cap")" "$(echo "$(mb "$work/cap") / $frames" | bc -l)" "$m_synth"
printf "| dataset | 8 cameras, 64² / 64² / 32² | %.1f s | %.2f frames/s | %d MB (%.2f MB/frame) | %d MB |\n" "$s_ds" "$(echo "$frames / $s_ds" | bc -l)" "$(mb "$work/ds")" "$(echo "$(mb "$work/ds") / $frames" | bc -l)" "$m_ds"
printf "| train | configs/small.toml, batch 4, flex, %d iterations (incl. start-up) | %.1f s | %.2f it/s | | %d MB |\n" "$iters" "$s_train" "$(echo "$iters / $s_train" | bc -l)" "$m_train"

#!/usr/bin/env bash
# The two-layer training step (Eq. 1 + 2, backward, AdamW) side by side in one run: twolayer on
# flex (`twolayer bench-step`, fused convolutions and, for comparison, Burn's im2col ops) and
# the PyTorch reference of the same networks (../shared/bench/torch_small_step.py), at `small`
# batch 4 and 8 and `tiny` batch 4. Prints a Markdown table (BENCHMARKS.md's comes from here).
# Usage: PYTHON=/path/to/venv/bin/python scripts/bench-step.sh [ITERATIONS]
# (the venv has torch==2.11.0; without it the PyTorch column says "n/a").
set -euo pipefail
cd "$(dirname "$0")/.."
iters=${1:-20}
py=${PYTHON:-python3}
ref=${TORCH_REFERENCE:-../shared/bench/torch_small_step.py}
cargo build --locked -q
bin=target/debug/twolayer
echo "$(lscpu | sed -n 's/^Model name: *//p'), $(nproc) CPUs; commit $(git rev-parse --short HEAD); $iters steps after 2 warm-ups"
echo
echo "| config | batch | twolayer, fused: median / min ms | twolayer, Burn im2col: median / min ms | PyTorch 2.11: mean / min ms | twolayer / PyTorch (min) |"
echo "|---|---|---|---|---|---|"
# A field of the one JSON object `bench-step --json` prints.
field() { python3 -c "import json, sys; print(round(json.load(sys.stdin)['$1'], 1))"; }
for case in "configs/small.toml 4" "configs/small.toml 8" "configs/tiny.toml 4"; do
  read -r cfg batch <<<"$case"
  fused=$($bin bench-step --config "$cfg" --batch "$batch" --iterations "$iters" --json 2>/dev/null)
  im2col=$($bin bench-step --config "$cfg" --batch "$batch" --iterations "$iters" --conv im2col --json 2>/dev/null)
  fm=$(field step_ms_median <<<"$fused"); fn=$(field step_ms_min <<<"$fused")
  im=$(field step_ms_median <<<"$im2col"); in=$(field step_ms_min <<<"$im2col")
  torch="n/a"; ratio="n/a"
  if row=$("$py" "$ref" --config "$cfg" --threads 2 --batch "$batch" --iters "$iters" --trunks grouped \
      --modes fwd+bwd+adamw 2>/dev/null | grep "avatar-grouped | fwd+bwd+adamw"); then
    tmean=$(awk -F'|' '{gsub(/ /,"",$4); print $4}' <<<"$row"); tmin=$(awk -F'|' '{gsub(/ /,"",$5); print $5}' <<<"$row")
    torch="$tmean / $tmin"; ratio=$(awk -v a="$fn" -v b="$tmin" 'BEGIN { printf "%.2f", a / b }')
  fi
  echo "| $(basename "$cfg" .toml) | $batch | $fm / $fn | $im / $in | $torch | $ratio |"
done

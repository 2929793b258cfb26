#!/usr/bin/env bash
# The training step at photo-resolution textures, side by side in one run (release build):
# - `configs/quality.toml` (64² geometry, 256² textures) at batch 4 and 8;
# - `small` with both maps at 256² (generated below from configs/small.toml: every width list
#   extended at the small config's narrowest width) at batch 4 and 8;
# each in twolayer (`bench-step`, with the fused convolutions' GFLOP/s beside the machine's SGEMM
# peak) and in PyTorch on the project's port of the same networks (`python -m twolayer.bench` on
# what `bench-step --export` wrote: the same parameters, tables and batch distributions), and in
# twolayer with the thin layers' direct convolution off (`--conv fused-gemm`: the GEMM path).
# Usage: PYTHON=/path/to/venv/bin/python scripts/bench-step-quality.sh [ITERATIONS]
# (the venv has torch==2.11.0, numpy and safetensors; without them the PyTorch column says "n/a").
set -euo pipefail
cd "$(dirname "$0")/.."
iters=${1:-10}
py=${PYTHON:-python3}
cargo build --release --locked -q
bin=target/release/twolayer
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
sed -e 's/^uv_size = 64/uv_size = 256/' \
    -e 's/^encoder_channels = \[16, 32, 32\].*/encoder_channels = [16, 32, 32, 32, 32]/' \
    -e 's/^channels = \[32, 16, 8\].*/channels = [32, 16, 8, 8, 8]/' \
    -e 's/^view_channels = \[16, 8\].*/view_channels = [16, 8, 8, 8]/' \
    configs/small.toml > "$tmp/small-256.toml"
echo "$(lscpu | sed -n 's/^Model name: *//p'), $(nproc) CPUs; commit $(git rev-parse --short HEAD); $iters steps after 2 warm-ups"
echo
echo "| config | batch | parameters | twolayer: median / min ms | fused convolutions GFLOP/s (% of SGEMM peak) | GEMM path: median / min ms | PyTorch 2.11: median / min ms | twolayer / PyTorch (min) |"
echo "|---|---|---|---|---|---|---|---|"
# A field of the one JSON object `bench-step --json` prints (Python expression on `d`).
field() { python3 -c "import json, sys; d = json.load(sys.stdin); print($1)"; }
for case in "configs/quality.toml 4" "configs/quality.toml 8" "$tmp/small-256.toml 4" "$tmp/small-256.toml 8"; do
  read -r cfg batch <<<"$case"
  rm -rf "$tmp/export"
  out=$($bin bench-step --config "$cfg" --batch "$batch" --iterations "$iters" --export "$tmp/export" --quiet --json 2>/dev/null)
  fm=$(field "round(d['step_ms_median'], 1)" <<<"$out"); fn=$(field "round(d['step_ms_min'], 1)" <<<"$out")
  params=$(field "d['parameters']" <<<"$out")
  rate=$(field "'%.1f (%.0f %%)' % (d['conv_gflops'], 100 * d['conv_gflops'] / d['sgemm_peak_gflops'])" <<<"$out")
  gemm=$($bin bench-step --config "$cfg" --batch "$batch" --iterations "$iters" --conv fused-gemm --quiet --json 2>/dev/null)
  gemm="$(field "round(d['step_ms_median'], 1)" <<<"$gemm") / $(field "round(d['step_ms_min'], 1)" <<<"$gemm")"
  torch="n/a"; ratio="n/a"
  if t=$(PYTHONPATH=python "$py" -m twolayer.bench "$tmp/export" --threads 2 --iters "$iters" --json 2>/dev/null); then
    tmed=$(field "round(d['step_ms_median'], 1)" <<<"$t"); tmin=$(field "round(d['step_ms_min'], 1)" <<<"$t")
    tparams=$(field "d['parameters']" <<<"$t")
    [[ "$tparams" == "$params" ]] || { echo "parameter counts differ: $params vs $tparams" >&2; exit 1; }
    torch="$tmed / $tmin"; ratio=$(awk -v a="$fn" -v b="$tmin" 'BEGIN { printf "%.2f", a / b }')
  fi
  name=$(basename "$cfg" .toml)
  echo "| $name | $batch | $params | $fm / $fn | $rate | $gemm | $torch | $ratio |"
done

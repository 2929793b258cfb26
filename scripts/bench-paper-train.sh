#!/usr/bin/env bash
# `configs/paper.toml` trained a few iterations on the demo's data (BENCHMARKS.md, "the paper's
# networks"): 8 frames of the demo's capture (CMU 01_01 frames 0..8, 24 cameras at 256², the
# default synth settings), its ground-truth meshes unwrapped at the paper's sizes (1024² geometry
# and textures, 256² ambient occlusion, every third camera), then `train` of paper.toml at batch 1
# (the seed's 8 does not fit in 24 GiB: batch 1 peaks at about 6.7 GB in `bench-step`) for
# ITERATIONS iterations, timed with its peak memory (`/usr/bin/time -v`).
# Usage: scripts/bench-paper-train.sh [OUT] [ITERATIONS]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-paper-train}
iters=${2:-4}
B=target/release/twolayer
cargo build --release --locked -q
mkdir -p "$out"
echo "$(lscpu | sed -n 's/^Model name: *//p'), $(nproc) CPUs; commit $(git rev-parse --short HEAD)"
printf 'extends = "%s/configs/paper.toml"\n\n[train]\nbatch_size = 1\ncheckpoint_every = %s\n' "$PWD" "$iters" > "$out/paper-b1.toml"
t0=$(date +%s)
$B synth --frames 0..8 --out "$out/capture" --force --quiet
t1=$(date +%s)
$B dataset --capture "$out/capture" --from-gt --out "$out/dataset" --geometry-size 1024 --texture-size 1024 \
  --ao-size 256 --camera-stride 3 --validation-fraction 0.25 --force --quiet
t2=$(date +%s)
echo "synth $((t1 - t0)) s, dataset $((t2 - t1)) s ($(du -sh "$out/dataset" | cut -f1))"
rm -rf "$out/run"
/usr/bin/time -v $B train --config "$out/paper-b1.toml" --data "$out/dataset" --run "$out/run" \
  --iterations "$iters" --json --quiet > "$out/train.json" 2> "$out/train.time"
python3 - "$out" <<'PY'
import json, re, sys
out = sys.argv[1]
s = json.load(open(f"{out}/train.json"))
t = open(f"{out}/train.time").read()
rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", t).group(1)) / 1e6
wall = re.search(r"Elapsed \(wall clock\) time.*: (.*)", t).group(1)
print(json.dumps({k: s[k] for k in s if not isinstance(s[k], (list, dict))}))
print(f"wall {wall}, peak RSS {rss:.2f} GB")
PY
sed -n '1p;$p' "$out/run/metrics.csv"

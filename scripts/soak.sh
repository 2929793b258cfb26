#!/usr/bin/env bash
# Soak: `tiny` training for ITERATIONS (default 2000) on a small synthetic capture, sampling the
# process's resident memory and open file descriptors every 0.5 s. The losses at 35 % and 70 % of
# the run are injected as NaN, so that the roll-back to the last checkpoint runs twice. Prints the curve's summary
# (RSS at 10 / 25 / 50 / 75 / 100 % of the run, the most file descriptors open) and writes the
# samples to OUT/soak.csv (seconds, iteration, rss_mb, fds).
# Usage: scripts/soak.sh [ITERATIONS] [OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
iterations="${1:-2000}"
out="${2:-out/soak}"
cargo build --locked --quiet
bin=target/debug/twolayer
rm -rf "$out" && mkdir -p "$out"
printf '[motion]\nframes = "20..36"\n[cameras]\nper_ring = 1\nwidth = 64\nheight = 64\n[render]\ntexture_size = 128\nao_rays = 8\n' > "$out/synth.toml"
"$bin" --quiet synth --config "$out/synth.toml" --out "$out/capture" > /dev/null
"$bin" --quiet dataset --capture "$out/capture" --from-gt --out "$out/dataset" --geometry-size 16 --texture-size 16 --ao-size 16 > /dev/null
"$bin" train --config configs/tiny.toml --data "$out/dataset" --run "$out/run" --iterations "$iterations" --checkpoint-every 100 \
  --inject-nan-at "$((iterations * 35 / 100)),$((iterations * 70 / 100))" > "$out/train.log" 2>&1 &
pid=$!
echo "seconds,iteration,rss_mb,fds" > "$out/soak.csv"
start=$(date +%s.%N)
while kill -0 "$pid" 2> /dev/null; do
  rss=$(awk '/^VmRSS:/ {printf "%.1f", $2 / 1024}' "/proc/$pid/status" 2> /dev/null || true)
  fds=$(ls "/proc/$pid/fd" 2> /dev/null | wc -l || true)
  it=$(tail -n 1 "$out/run/metrics.csv" 2> /dev/null | cut -d, -f1 || true)
  now=$(date +%s.%N)
  [ -n "$rss" ] && echo "$(awk -v a="$now" -v b="$start" 'BEGIN { printf "%.1f", a - b }'),${it:-0},$rss,$fds" >> "$out/soak.csv"
  sleep 0.5
done
wait "$pid"
echo "CPU: $(lscpu | sed -n 's/^Model name: *//p'), commit $(git rev-parse --short HEAD), tiny, $iterations iterations"
echo "roll-backs: $(grep -c 'rolling back' "$out/train.log"); $(grep '^trained' "$out/train.log")"
python3 - "$out/soak.csv" <<'PY'
import csv, sys
rows = [r for r in csv.DictReader(open(sys.argv[1])) if r["iteration"].isdigit()]
n = max(int(r["iteration"]) for r in rows)
def at(frac):
    target = frac * n
    return min(rows, key=lambda r: abs(int(r["iteration"]) - target))
print("| progress | iteration | seconds | RSS (MB) | open fds |")
print("|---|---|---|---|---|")
for f in (0.1, 0.25, 0.5, 0.75, 1.0):
    r = at(f)
    print(f"| {int(f * 100)} % | {r['iteration']} | {float(r['seconds']):.0f} | {r['rss_mb']} | {r['fds']} |")
late = [float(r["rss_mb"]) for r in rows if int(r["iteration"]) >= 0.1 * n]
print(f"\nafter 10 %: RSS min {min(late):.1f}, max {max(late):.1f} MB; most open fds {max(int(r['fds']) for r in rows)}")
PY

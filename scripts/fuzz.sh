#!/usr/bin/env bash
# Mutation-fuzz every file reader (`twolayer fuzz`) for SECONDS each (default 600) and print a
# Markdown table. Inputs that make a reader panic, hang or run out of memory are saved under
# fuzz-found/<reader>/; copy them to tests/fuzz/<reader>/ to keep them as regression tests.
# Usage: scripts/fuzz.sh [SECONDS] [READER...]
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-600}"
shift || true
cargo build --locked --quiet
# A copy, so that rebuilding while it runs does not change the binary under test.
bin=$(mktemp -d)/twolayer
cp target/debug/twolayer "$bin"
readers=("$@")
if [ ${#readers[@]} -eq 0 ]; then
  readers=(obj ply bvh rig weights target image safetensors synth-config register-config train-config checkpoint-state
           capture-json cameras-json keypoints2d keypoints3d registration-json dataset-manifest)
fi
echo "CPU: $(lscpu | sed -n 's/^Model name: *//p'), commit $(git rev-parse --short HEAD), ${seconds} s per reader"
echo
echo "| reader | cases | seconds | slowest case (s) | peak RSS (MB) | result |"
echo "|---|---|---|---|---|---|"
status=0
for r in "${readers[@]}"; do
  # The per-case watchdog catches a hung reader; `timeout` bounds the whole run besides.
  if out=$(timeout $(( ${seconds%.*} + 120 )) "$bin" fuzz "$r" --seconds "$seconds" --found fuzz-found 2>&1); then
    result="no panic, hang or OOM"
  else
    # A reader that aborted the process (an allocation failure) leaves its input in .current/.
    result="FOUND: $(echo "$out" | grep -v ' cases in ' | head -1) (input in fuzz-found/)"
    status=1
  fi
  line=$(echo "$out" | grep " cases in " | tail -1 || true)
  # "<reader>: N cases in S s, slowest T s, peak RSS M MB"
  read -r cases secs slow rss < <(echo "$line" | sed -E 's/^[^:]+: ([0-9]+) cases in ([0-9.]+) s, slowest ([0-9.]+) s, peak RSS ([0-9]+) MB/\1 \2 \3 \4/')
  echo "| $r | ${cases:-?} | ${secs:-?} | ${slow:-?} | ${rss:-?} | $result |"
done
exit $status

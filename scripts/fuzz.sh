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
  cases="?" secs="?" slow="?" rss="?"
  if out=$(timeout $(( ${seconds%.*} + 120 )) "$bin" fuzz "$r" --seconds "$seconds" --found fuzz-found --json 2>"$bin.err"); then
    result="no panic, hang or OOM"
    # `fuzz --json`: one object per reader, [{"reader", "cases", "seconds", "slowest_s", "peak_rss_mb"}].
    read -r cases secs slow rss < <(python3 -c "import json, sys; d = json.load(sys.stdin)[0]; print(d['cases'], '%.1f' % d['seconds'], '%.3f' % d['slowest_s'], d['peak_rss_mb'])" <<<"$out")
  else
    # A reader that aborted the process (an allocation failure) leaves its input in .current/.
    result="FOUND: $(grep -v ' cases in ' "$bin.err" | head -1) (input in fuzz-found/)"
    status=1
  fi
  echo "| $r | $cases | $secs | $slow | $rss | $result |"
done
exit $status

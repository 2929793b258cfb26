#!/usr/bin/env bash
# Screenshot of a `twolayer view` page in headless Chromium (Debian's `chromium`):
#   viewer/screenshot.sh PAGE.html OUT.png [HASH] [WIDTHxHEIGHT]
# HASH sets the page's state the way its controls do (`time=0`, `time=0&clothing=0`).
# WebGL runs on SwiftShader (no GPU needed); the network flags keep Chromium from calling out.
set -euo pipefail
page=$(realpath "$1"); out=$2; hash=${3:-time=0}; size=${4:-480x640}
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
timeout 120 chromium --headless --no-sandbox --disable-gpu --use-angle=swiftshader --enable-unsafe-swiftshader \
  --disable-quic --no-first-run --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --window-size="${size/x/,}" --virtual-time-budget=10000 \
  --screenshot="$out" "file://$page#$hash" 2>/dev/null
test -s "$out"

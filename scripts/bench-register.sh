#!/usr/bin/env bash
# Registration benchmark: seconds per frame of every stage of `twolayer register` (13,380-vertex
# MakeHuman body) and peak memory, on a capture (default: a fresh default synthetic capture).
# Prints the report's stage table. Usage: scripts/bench-register.sh [FRAMES] [CAPTURE]
set -euo pipefail
cd "$(dirname "$0")/.."
frames=${1:-10}
cargo build --locked -q
bin=target/debug/twolayer
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
capture=${2:-}
if [ -z "$capture" ]; then
  capture="$work/cap"
  $bin synth --out "$capture" --frames "0..$frames" >/dev/null
fi
/usr/bin/time -f "peak RSS %M kB, wall %e s" $bin register --capture "$capture" --out "$work/reg" --frames "0..$frames" 2>"$work/time" >/dev/null
sed -n '/| stage |/,$p' "$work/reg/report.md"
tail -1 "$work/time"

#!/usr/bin/env bash
# Registration across synthetic captures that each vary one thing against the default capture
# (configs/synth.toml): the motion segment (three parts of CMU 01_01, one of them its fastest),
# the clip length (40 and 120 frames), the subject's shape, the garment's looseness (15 and 30 mm)
# and the cameras (24 and 12). Each capture is synthesised, registered with configs/register.toml
# and scored against its ground truth; one Markdown table is printed (lengths in mm).
#
# Usage: scripts/bench-register-suite.sh [--quick] [--release] [--config FILE] [OUT]
#   (default OUT: out/register-suite; --config: register's settings instead of configs/register.toml)
#   --quick: every row with 12 frames (enough for the skeleton and body-shape stages) in 12
#   cameras at 160² (minutes).
#   --release: the release build (the full suite, 520 frames in 24 cameras, in about an hour).
set -euo pipefail
cd "$(dirname "$0")/.."
quick=0
profile=debug
if [ "${1:-}" = "--quick" ]; then quick=1; shift; fi
if [ "${1:-}" = "--release" ]; then profile=release; shift; fi
config=configs/register.toml
if [ "${1:-}" = "--config" ]; then config=$(realpath "$2"); shift 2; fi
out="${1:-out/register-suite}"
mkdir -p "$out"
if [ $profile = release ]; then cargo build --locked --quiet --release; else cargo build --locked --quiet; fi
bin=$(mktemp -d)/twolayer
cp "target/$profile/twolayer" "$bin"

# The fastest 40 frames of the clip resampled to 30 fps (the capture's frame numbering): the
# window with the largest summed change of every joint rotation channel, in degrees.
fastest=$(python3 - <<'EOF'
text = open("data/assets/cmu/01_01.bvh").read()
rows = text[text.index("Frame Time:"):].split("\n")[1:]
rows = [list(map(float, r.split())) for r in rows if r.strip()]
res = [rows[min(len(rows) - 1, round(t * 4))] for t in range(len(rows) // 4)]
speed = [sum(abs(a - b) for a, b in zip(res[t][3:], res[t - 1][3:])) for t in range(2, len(res))]
best = max(range(len(speed) - 40), key=lambda s: sum(speed[s:s + 40])) + 2
print(f"{best}..{best + 40}")
EOF
)

# name | motion frames | extra TOML
rows=(
  "default segment, 40 frames|1..41|"
  "middle segment, 40 frames|300..340|"
  "fastest segment ($fastest)|$fastest|"
  "default segment, 120 frames|1..121|"
  "middle segment, 120 frames|300..420|"
  "heavier, shorter subject|1..41|[subject.shape]\nuniversal-male-young-averagemuscle-maxweight = 0.8\nmale-young-averagemuscle-averageweight-minheight = 0.6\n"
  "slim, taller subject|1..41|[subject.shape]\nuniversal-male-young-averagemuscle-minweight = 0.7\nmale-young-averagemuscle-averageweight-maxheight = 0.5\n"
  "looser garment (30 mm)|1..41|[garment]\nlooseness_mm = 30.0\n"
  "12 cameras|1..41|[cameras]\nper_ring = 4\n"
)

echo "CPU: $(lscpu | sed -n 's/^Model name: *//p'), commit $(git rev-parse --short HEAD)$([ $quick = 1 ] && echo ', --quick: 12 frames, 12 cameras at 160² per row')"
echo
echo "register config: $config"
echo
echo "| capture | frames | clothing (mm) | garment's rim → layer (mm) | inner under the clothing (mm) | inner elsewhere (mm) | clothing within ε | texture drift | s / frame |"
echo "|---|---|---|---|---|---|---|---|---|"
i=0
for row in "${rows[@]}"; do
  IFS='|' read -r name frames extra <<<"$row"
  i=$((i + 1))
  dir="$out/$i"
  mkdir -p "$dir"
  if [ $quick = 1 ]; then
    start=${frames%%..*}
    frames="$start..$((start + 12))"
    extra="${extra/\[cameras\]\\nper_ring = 4\\n/}"
    extra="$extra\n[cameras]\nper_ring = 4\nwidth = 160\nheight = 160\n[render]\ntexture_size = 128\nao_rays = 8\n"
  fi
  printf "extends = \"synth.toml\"\n[motion]\nframes = \"%s\"\n$extra" "$frames" >"$dir/synth.next.toml"
  # A capture synthesised by an earlier run from the same settings is registered again as it is.
  if ! { [ -f "$dir/capture/capture.json" ] && cmp -s "$dir/synth.next.toml" "$dir/synth.toml"; }; then
    mv "$dir/synth.next.toml" "$dir/synth.toml"
    "$bin" synth --config "$dir/synth.toml" --out "$dir/capture" --quiet >/dev/null
  fi
  rm -f "$dir/synth.next.toml"
  "$bin" register --capture "$dir/capture" --config "$config" --out "$dir/registered" --quiet >/dev/null
  python3 - "$dir/registered/report.json" "$name" <<'EOF'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"| {sys.argv[2]} | {r['frames']} | {r['clothing_surface_error_mm']['mean']:.2f} | "
      f"{r['garment_rim_gap_mm']['mean']:.2f} | "
      f"{r['inner_under_clothing_error_mm']['mean']:.2f} | {r['inner_visible_error_mm']['mean']:.2f} | "
      f"{r['penetrating_vertices']} | {r['clothing_texture_drift_texels']['mean']:.2f} | {r['seconds_per_frame']:.2f} |")
EOF
done
echo
echo "Targets (the project's): clothing ≤ 3 mm, inner layer ≤ 5 mm, 0 clothing vertices within ε."

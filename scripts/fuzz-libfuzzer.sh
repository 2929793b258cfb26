#!/usr/bin/env bash
# Coverage-guided fuzzing of every byte-level reader (fuzz/, cargo-fuzz + libFuzzer): builds the
# targets (instrumented for coverage, no sanitizer, on the stable toolchain with
# RUSTC_BOOTSTRAP=1 for cargo-fuzz's flags), then runs each for SECONDS (default 600) from a copy
# of its committed seed corpus (fuzz/corpus/<target>/), JOBS at a time (default 2). A case slower
# than 5 s (a hang), a panic or more than 4 GiB is a finding, saved under fuzz/artifacts/<target>/.
# Prints one Markdown row per target: time, executions, coverage (edges), corpus, findings.
# Needs: cargo install cargo-fuzz. Usage: scripts/fuzz-libfuzzer.sh [SECONDS] [JOBS] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-600}; jobs=${2:-2}; shift $(( $# > 2 ? 2 : $# )) || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(obj ply bvh rig weights target image safetensors capture_json toml_config glb checkpoint_manifest)
(cd fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz build --sanitizer none -O >/dev/null)
bin=fuzz/target/x86_64-unknown-linux-gnu/release
mkdir -p fuzz/work fuzz/artifacts
run() {
  local t=$1 log=fuzz/work/$1.log
  rm -rf "fuzz/work/$t"; mkdir -p "fuzz/work/$t" "fuzz/artifacts/$t"
  "$bin/$t" "fuzz/work/$t" "fuzz/corpus/$t" -max_total_time="$secs" -timeout=5 -rss_limit_mb=4096 \
    -max_len=65536 -print_final_stats=1 -artifact_prefix="fuzz/artifacts/$t/" >"$log" 2>&1 || true
  local cov execs units found
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | awk '{print $2}')
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
  units=$(ls "fuzz/work/$t" | wc -l)
  found=$(ls "fuzz/artifacts/$t" | wc -l)
  echo "| $t | $secs | ${execs:-?} | ${cov:-?} | $units | $found |"
}
echo "$(lscpu | sed -n 's/^Model name: *//p'), $(nproc) CPUs; commit $(git rev-parse --short HEAD); $jobs targets at a time"
echo
echo "| target | seconds | executions | coverage (edges) | corpus | findings |"
echo "|---|---|---|---|---|---|"
export -f run; export secs bin
printf '%s\n' "${targets[@]}" | xargs -P "$jobs" -I{} bash -c 'run {}'

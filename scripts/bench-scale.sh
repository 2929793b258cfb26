#!/usr/bin/env bash
# BENCHMARKS "at scale": the registration and the alignment of a capture as one task and as two
# array tasks side by side on this machine (wall time, CPU seconds, peak RSS per task), and the
# per-shard costs a projection to more frames and nodes uses.
#
#   scripts/bench-scale.sh CAPTURE RUN OUT [ALIGN_ITERATIONS]
#
# CAPTURE: a capture folder (the demo's: out/demo/capture); RUN: a run trained on a dataset of
# it (out/demo/run); OUT: a new folder for the outputs. The two tasks run as two processes at
# once with --shard 1/2 and 2/2, which is what a 2-task array job on one node runs.
set -euo pipefail
cap=${1:?usage: bench-scale.sh CAPTURE RUN OUT [ALIGN_ITERATIONS]}
run=${2:?usage}
out=${3:?usage}
iters=${4:-100}
bin=${TWOLAYER:-target/release/twolayer}
cfg=configs/register-array.toml
mkdir -p "$out"
lscpu | grep -E "^(Model name|CPU\(s\))" >&2
timed() { # NAME COMMAND…: one line "NAME wall_s user_s sys_s max_rss_kb"
    local name=$1
    shift
    /usr/bin/time -f "$name %e %U %S %M" -o "$out/$name.time" "$@" --quiet >"$out/$name.log" 2>&1
    cat "$out/$name.time"
}
both() { # NAME COMMAND…: the command as shards 1/2 and 2/2 at once, each timed, then their wall time
    local name=$1 start
    shift
    start=$(date +%s.%N)
    timed "$name-1" "$@" --shard 1/2 --out "$out/$name-1" &
    timed "$name-2" "$@" --shard 2/2 --out "$out/$name-2" &
    wait
    echo "$name-both $(echo "$(date +%s.%N) - $start" | bc)"
}
timed templates "$bin" register --capture "$cap" --config "$cfg" --frames 0..30 --out "$out/templates"
timed register-1task "$bin" register --capture "$cap" --config "$cfg" --templates "$out/templates" --out "$out/register-1task"
both register "$bin" register --capture "$cap" --config "$cfg" --templates "$out/templates"
timed register-merge "$bin" merge --parts "$out/register-1" "$out/register-2" --out "$out/register-merged"
diff -r -q -x report.json -x report.md -x merge.json -x shard.json -x .twolayer-output \
    "$out/register-merged" "$out/register-1task" && echo "register: merged = 1 task"
timed align-1task "$bin" align --run "$run" --capture "$cap" --iterations "$iters" --out "$out/align-1task"
both align "$bin" align --run "$run" --capture "$cap" --iterations "$iters"
timed align-merge "$bin" merge --parts "$out/align-1" "$out/align-2" --out "$out/align-merged"
diff -r -q -x align.json -x merge.json -x shard.json -x .twolayer-output \
    "$out/align-merged" "$out/align-1task" && echo "align: merged = 1 task"

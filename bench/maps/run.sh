#!/usr/bin/env bash
# Times the gaze maps, release build: the criterion benches of gazemap-maps (one 1280×720
# frame's heat map with the 50/95% contours, one core; the exact per-pixel map; the whole
# picture; the road camera's road-plane map), the accumulation of an 18 000-frame drive on a
# 1280×720 map on 2 threads (the `accumulate_drive` example), and end to end `gazemap render`
# on the demo's simulated study (per-frame PNGs, and --accumulate of ≈ 19 000 frames).
# Prints one line per measurement for BENCHMARKS.md. Seeded.
#
#   bench/maps/run.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
target="${CARGO_TARGET_DIR:-target}"
cargo build --release --quiet --bin gazemap
GAZEMAP="$target/release/gazemap"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
now() { date +%s.%N; }
echo "machine: $(nproc) cores, $(uname -sm)"

cargo bench --quiet -p gazemap-maps --bench maps 2>&1 | grep -E '^(frame|tail)|time:'
RAYON_NUM_THREADS=2 cargo run --release --quiet -p gazemap-maps --example accumulate_drive

"$GAZEMAP" simulate --out "$work/sim" > /dev/null
"$GAZEMAP" train --frames "$work/sim/frames.csv" --markers "$work/sim/markers.json" --out "$work/gaze.model" > /dev/null
common=(--model "$work/gaze.model" --frames "$work/sim/frames.csv" --markers "$work/sim/markers.json" --camera examples/cabin_camera.json)
t0=$(now)
RAYON_NUM_THREADS=2 "$GAZEMAP" render "${common[@]}" --frames-select 0..600 --accumulate --out "$work/acc" 2> /dev/null
t1=$(now)
n=$(python3 -c "import json,sys; print(json.load(open('$work/acc/accumulated.json'))['frames'])")
printf 'render --accumulate, %s frames, 1280x720, 2 threads (whole-input prediction included): %.2f s (bar: 18 000 frames <= 60 s)\n' "$n" "$(echo "$t1 - $t0" | bc)"
t0=$(now)
RAYON_NUM_THREADS=2 "$GAZEMAP" render "${common[@]}" --frames-select 400..410 --out "$work/png" 2> /dev/null
t1=$(now)
m=$(ls "$work/png" | wc -l)
printf 'render, %s PNG pictures 1280x720, 2 threads: %.2f s\n' "$m" "$(echo "$t1 - $t0" | bc)"

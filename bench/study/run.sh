#!/usr/bin/env bash
# Times `gazemap demo` (full size, presets full and paper, and --quick) and `gazemap predict`
# (frames/s from a stream on standard input, running and whole-input normalization), release
# build. Prints one line per measurement for
# BENCHMARKS.md. Seeded: the demo's study seed is fixed (2017) and the model seed is 0.
#
#   bench/study/run.sh            # builds the release binary into $CARGO_TARGET_DIR (or target/)
#   GAZEMAP=/path/to/gazemap bench/study/run.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
target="${CARGO_TARGET_DIR:-target}"
if [[ -z "${GAZEMAP:-}" ]]; then
  cargo build --release --quiet --bin gazemap
  GAZEMAP="$target/release/gazemap"
fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
now() { date +%s.%N; }

echo "machine: $(nproc) cores, $(uname -sm)"

t0=$(now)
"$GAZEMAP" demo --quick --out "$work/quick" > /dev/null
t1=$(now)
printf 'demo --quick: %.2f s (bar: <= 10 s)\n' "$(echo "$t1 - $t0" | bc)"

t0=$(now)
"$GAZEMAP" demo --out "$work/full" > "$work/full.txt"
t1=$(now)
printf 'demo (full size, preset full, 16 folds x 2 phases): %.2f s (bar: <= 60 s on 2 cores)\n' "$(echo "$t1 - $t0" | bc)"

t0=$(now)
"$GAZEMAP" demo --preset paper --out "$work/paper" > /dev/null
t1=$(now)
printf 'demo --preset paper (exact GPs on 2000-frame subsets): %.2f s\n' "$(echo "$t1 - $t0" | bc)"

frames="$work/full/data/frames.csv"
"$GAZEMAP" train --frames "$frames" --markers "$work/full/data/markers.json" --out "$work/gaze.model" > /dev/null
n=$(($(grep -vc '^#' "$frames") - 1))
for mode in running whole; do
  t0=$(now)
  "$GAZEMAP" predict --model "$work/gaze.model" --frames - --normalization "$mode" --out - \
    < "$frames" > "$work/pred.jsonl"
  t1=$(now)
  lines=$(wc -l < "$work/pred.jsonl")
  [[ "$lines" -eq "$n" ]] || { echo "predict wrote $lines records for $n frames" >&2; exit 1; }
  printf 'predict --normalization %s (stdin -> stdout, %d frames): %.0f frames/s (bar: >= 10000)\n' \
    "$mode" "$n" "$(echo "$n / ($t1 - $t0)" | bc -l)"
done

#!/usr/bin/env bash
# Vision benchmarks (release build) on rendered 1280×720 headband frames: bench_throughput
# (issue 15: random poses without tracking and a continuous sequence with tracking, the former
# and the default contrast threshold, 1 worker and every core; wall and CPU time per frame,
# recall, pose error), then bench_headpose (the C library's detection alone versus
# gazemap-vision's detection + tag pose + fusion, 1 and 2 C threads).
# Usage: bench/vision/run.sh [FRAMES]   (default 240)
# Paste the printed table into BENCHMARKS.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
FRAMES="${1:-240}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}"
echo "machine: $(nproc) cores, $(uname -m); $(rustc --version)"
echo "load: $(uptime)"
nice -n 19 cargo run --quiet --release -p gazemap-vision --example bench_throughput -- "$FRAMES"
nice -n 19 cargo run --quiet --release -p gazemap-vision --example bench_headpose -- "$FRAMES"
echo "load: $(uptime)"

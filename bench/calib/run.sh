#!/usr/bin/env bash
# Calibration benchmark (release build): the issue's scene — the simulator's car with 21 marker
# tags and 6 helpers (27 tags), the driver camera's reference image and 20 photos at 1280×960,
# rendered — then AprilTag detection (2 C threads) + solve, and the refinement alone (best of 5
# solves). Rendering is not timed (it stands for the camera).
# Usage: bench/calib/run.sh      Paste the printed lines into BENCHMARKS.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}"
echo "machine: $(nproc) cores, $(uname -m); $(rustc --version); load: $(cut -d' ' -f1-3 /proc/loadavg)"
cargo run --quiet --release -p gazemap-calib --example calib_scenes -- bench
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"

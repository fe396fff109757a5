#!/usr/bin/env bash
# Importer throughput: `gazemap import` on 1 M-row files (release build), end to end: read,
# convert, write the frames CSV. Usage, from the repository root:
#   cargo build --release && bench/import/run.sh [ROWS]
#   GAZEMAP_BEFORE=/path/to/main/gazemap bench/import/run.sh 1000000   # side by side
set -euo pipefail
rows=${1:-1000000}
bin=${GAZEMAP:-target/release/gazemap}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
python3 - "$dir" "$rows" <<'PY'
import math, sys, random
d, n = sys.argv[1], int(sys.argv[2])
random.seed(1)
with open(f"{d}/openface.csv", "w") as f:
    # OpenFace 2.x FeatureExtraction -pose: its first columns and the pose, ", " separators.
    f.write("frame, face_id, timestamp, confidence, success, pose_Tx, pose_Ty, pose_Tz, pose_Rx, pose_Ry, pose_Rz\n")
    for k in range(n):
        t = k / 30
        f.write(f"{k+1}, 0, {t:.3f}, 0.98, 1, {10*math.sin(t):.1f}, {-20+5*math.cos(t):.1f}, {600+30*math.sin(t/3):.1f}, "
                f"{0.1*math.sin(t/2):.3f}, {0.5*math.sin(t/5):.3f}, {0.05*math.cos(t):.3f}\n")
with open(f"{d}/generic.csv", "w") as f:
    f.write("frame,time_s,tx,ty,tz,rx,ry,rz\n")
    for k in range(n):
        t = k / 30
        f.write(f"{k},{t:.4f},{10*math.sin(t):.2f},{-20+5*math.cos(t):.2f},{600+30*math.sin(t/3):.2f},"
                f"{5*math.sin(t/2):.3f},{30*math.sin(t/5):.3f},{3*math.cos(t):.3f}\n")
with open(f"{d}/mediapipe.jsonl", "w") as f:
    for k in range(n):
        y = 0.5 * math.sin(k / 150)
        c, s = math.cos(y), math.sin(y)
        f.write('{"frame": %d, "timestamp_ms": %.1f, "matrix": [[%.6f, 0.0, %.6f, 1.5], [0.0, 1.0, 0.0, -2.0], [%.6f, 0.0, %.6f, -60.0], [0.0, 0.0, 0.0, 1.0]]}\n'
                % (k, k * 1000 / 30, c, s, -s, c))
PY
# Each importer writes a new output file (as a user importing a recording does; replacing an
# existing 120 MB output adds the unlink of the old one to the rename). With GAZEMAP_BEFORE set
# (e.g. a release binary of main), each importer runs with both binaries back to back, the
# outputs are compared byte for byte and the ratio is printed. CPU time is user + system, from
# /usr/bin/time; the load average is printed before and after, since the machine may be shared.
before=${GAZEMAP_BEFORE:-}
runs=${RUNS:-2}
one() {
  local bin=$1 out=$2; shift 2
  rm -f "$out"
  /usr/bin/time -f "%e %U %S" -o "$dir/time" "$bin" import "$@" --out "$out" > /dev/null
  read -r wall user sys < "$dir/time"
  echo "$wall $(python3 -c "print(round($user + $sys, 2))")"
}
run() {
  local name=$1; shift
  for k in $(seq "$runs"); do
    local new old=""
    new=$(one "$bin" "$dir/new.csv" "$@")
    if [ -n "$before" ]; then
      old=$(one "$before" "$dir/old.csv" "$@")
      cmp -s "$dir/old.csv" "$dir/new.csv" || { echo "$name: outputs differ" >&2; exit 1; }
    fi
    python3 - "$name" "$rows" "$new" "$old" <<'PY'
import sys
name, rows, new, old = sys.argv[1], int(sys.argv[2]), sys.argv[3].split(), sys.argv[4].split()
wall, cpu = map(float, new)
line = f"{name:<10} {rows:,} rows: {wall:.2f} s wall, {cpu:.2f} s CPU, {rows / wall / 1e6:.2f} M rows/s"
if old:
    ow, oc = map(float, old)
    line += f" | before {ow:.2f} s wall, {oc:.2f} s CPU, {rows / ow / 1e6:.2f} M rows/s | {ow / wall:.2f}x faster, outputs identical"
print(line)
PY
  done
}
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
run openface openface "$dir/openface.csv"
run generic generic "$dir/generic.csv" --euler-order XYZ --angle-unit deg --length-unit mm \
  --camera-axes x-right,y-down,z-forward --head-axes x-left,y-down,z-backward
run mediapipe mediapipe "$dir/mediapipe.jsonl"
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"

#!/usr/bin/env bash
# Peak memory of `gazemap headpose` against the length of its input (issue 14: it streams its
# records, so the peak must stay flat): a short video of a small simulated study, repeated to N
# frames on standard input (the YUV4MPEG2 header once, the frames over and over). Release build.
# Usage, from the repository root:
#   cargo build --release && bench/headpose/memory.sh [N ...]      # default: 350 1400 5600 11200
set -euo pipefail
bin=${GAZEMAP:-target/release/gazemap}
counts=("$@")
[ ${#counts[@]} -gt 0 ] || counts=(350 1400 5600 11200)
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
# 2 drivers, one look per marker, 2 frames/s, short road looks: 350 frames at the default seed.
cat > "$dir/small.toml" <<'TOML'
[study]
looks_per_marker = 1
frame_rate_hz = 2.0
[drivers]
count = 2
male = 1
[phases.parked]
between_looks_s = { min = 0.5, max = 0.6 }
[phases.driving]
between_looks_s = { min = 0.5, max = 0.6 }
TOML
"$bin" simulate --config "$dir/small.toml" --out "$dir/sim" --video - > "$dir/v.y4m" 2> /dev/null
repeat() {
  python3 - "$dir/v.y4m" "$1" <<'PY'
import sys
path, n = sys.argv[1], int(sys.argv[2])
data = open(path, "rb").read()
end = data.index(b"\n") + 1
header, body = data[:end], data[end:]
w = int(header.split(b" W")[1].split(b" ")[0])
h = int(header.split(b" H")[1].split(b" ")[0])
size = 6 + w * h  # "FRAME\n" and the mono plane
frames = [body[k:k + size] for k in range(0, len(body), size)]
assert all(f.startswith(b"FRAME\n") and len(f) == size for f in frames), "mono frames"
out = sys.stdout.buffer
out.write(header)
for k in range(n):
    out.write(frames[k % len(frames)])
PY
}
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for n in "${counts[@]}"; do
  repeat "$n" | /usr/bin/time -f "%e %U %S %M" -o "$dir/time" "$bin" headpose --frames - \
    --camera examples/driver_camera.json --headband examples/headband.json \
    --out "$dir/hp.csv" > /dev/null 2>&1
  read -r wall user sys rss < "$dir/time"
  rows=$(($(wc -l < "$dir/hp.csv") - 1))
  echo "$n frames: $wall s wall, $user s user, $sys s system, peak RSS $((rss / 1024)) MB, $rows rows written"
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"

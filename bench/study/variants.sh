#!/usr/bin/env bash
# The confidence-region variants of issue 12 on the default study (seed 2017) and a second seed
# (2018), held-out drivers, both phases: `full` (homoscedastic, independent angles), and the
# `calibrated` preset with and without its parts (the rows of docs/model.md's comparison). Prints, per seed, Table I's test entries of every variant side by side with
# the mean 95% region and the test NLPD (from each report.json), and the wall time of each
# evaluation. Release build; seeded (study seed, model seed 0). The heteroscedastic rows
# (`--noise heteroscedastic`, issue 12) are the last three variants. ONLY=REGEX runs only the
# variants whose name matches (e.g. ONLY=heteroscedastic), SEEDS="2017" only one seed.
#
#   bench/study/variants.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/../.."
target="${CARGO_TARGET_DIR:-target}"
if [[ -z "${GAZEMAP:-}" ]]; then
  cargo build --release --quiet --bin gazemap
  GAZEMAP="$target/release/gazemap"
fi
out="${1:-$(mktemp -d)}"
mkdir -p "$out"
now() { date +%s.%N; }
variants=(
  "full|--preset full"
  "calibrated, predicted group, leave one driver out|--preset calibrated --calibration-zones predicted-group --calibration-folds 0 --calibration-scores 600"
  "calibrated (default)|--preset calibrated"
  "calibrated, inner fits on every frame|--preset calibrated --calibration-frames 100000"
  "calibrated, no correlation|--preset calibrated --no-correlation"
  "calibrated, no conformal|--preset calibrated --no-conformal"
  "calibrated, heteroscedastic|--preset calibrated --noise heteroscedastic"
  "calibrated, heteroscedastic, no conformal|--preset calibrated --noise heteroscedastic --no-conformal"
  "full, heteroscedastic|--preset full --noise heteroscedastic"
)
for seed in ${SEEDS:-2017 2018}; do
  "$GAZEMAP" simulate --seed "$seed" --out "$out/sim$seed" > /dev/null
  for v in "${variants[@]}"; do
    name="${v%%|*}"; flags="${v#*|}"
    if [[ -n "${ONLY:-}" && ! "$name" =~ $ONLY ]]; then continue; fi
    dir="$out/seed$seed-$(echo "$name" | tr -c 'a-z0-9' '_')"
    t0=$(now)
    # shellcheck disable=SC2086
    "$GAZEMAP" evaluate --frames "$out/sim$seed/frames.csv" --markers "$out/sim$seed/markers.json" \
      --out "$dir" $flags > "$dir.txt"
    t1=$(now)
    printf 'seed %s, %s: %.1f s\n' "$seed" "$name" "$(echo "$t1 - $t0" | bc)"
    python3 - "$dir/report.json" "$name" "$seed" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
for phase, p in r["phases"].items():
    t = r["table1"][phase]
    for key in ["ci50", "ci75", "ci95"]:
        cells = " | ".join(f'{100 * t[g]["test"][key]:.2f}%' if t[g]["test"][key] is not None else "—"
                           for g in ["all", "left_windshield", "right_windshield", "outside_windshield"])
        m = p["metrics"]
        print(f'| {sys.argv[3]} | {phase} | {key} | {sys.argv[2]} | {cells} | '
              f'{100 * m["solid_angle_95_sphere_share"]:.2f}% | {m["nlpd"]["test"]:.3f} |')
PY
  done
done

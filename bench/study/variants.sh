#!/usr/bin/env bash
# The confidence-region variants of issue 12 on the default study (seed 2017) and a second seed
# (2018), held-out drivers, both phases: `full` (homoscedastic, independent angles), and the
# `calibrated` preset with and without its parts (the rows of docs/model.md's comparison). Prints, per seed, Table I's test entries of every variant side by side with
# the mean 95% region and the test NLPD (from each report.json), and the wall time of each
# evaluation. Release build; seeded (study seed, model seed 0). The heteroscedastic rows
# (`--noise heteroscedastic`, issue 12) are the last three variants. ONLY=REGEX runs only the
# variants whose name matches (e.g. ONLY=heteroscedastic), SEEDS="2017" only one seed.
# The driver-level jackknife+ / CV+ rows (`--conformal-method`), the head yaw × pitch zones and
# the linear noise basis are the variants after `full, heteroscedastic`; the coregionalized
# angles (`--angles coregionalized`, one exact ICM per fold on 1000 frames) the last two. Each evaluation's
# wall and CPU time (user + sys of the process) is printed. At the end, per seed, the
# trade-off of coverage against area of every variant run (examples/tradeoff.rs) is written
# to OUT_DIR/tradeoff-SEED/ (tradeoff.md, tradeoff.png). NICE=19 runs the evaluations niced.
#
#   bench/study/variants.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/../.."
target="${CARGO_TARGET_DIR:-target}"
if [[ -z "${GAZEMAP:-}" ]]; then
  cargo build --release --quiet --bin gazemap
  GAZEMAP="$target/release/gazemap"
fi
if [[ -z "${TRADEOFF:-}" ]]; then
  cargo build --release --quiet -p gazemap-study --example tradeoff
  TRADEOFF="$target/release/examples/tradeoff"
fi
out="${1:-$(mktemp -d)}"
mkdir -p "$out"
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
  "calibrated, CV+ (5 driver folds)|--preset calibrated --conformal-method cv-plus"
  "calibrated, jackknife+ (leave one driver out)|--preset calibrated --conformal-method jackknife-plus"
  "calibrated, CV+ with frames as units|--preset calibrated --conformal-method cv-plus-frames"
  "calibrated, heteroscedastic, CV+ with frames as units|--preset calibrated --noise heteroscedastic --conformal-method cv-plus-frames"
  "calibrated, zones = head yaw x pitch|--preset calibrated --calibration-zones head-bins"
  "calibrated, heteroscedastic, linear basis|--preset calibrated --noise heteroscedastic-linear"
  "full, coregionalized|--preset full --angles coregionalized"
  "calibrated, coregionalized|--preset calibrated --angles coregionalized"
)
TIMEFORMAT='%R %U %S'
for seed in ${SEEDS:-2017 2018}; do
  "$GAZEMAP" simulate --seed "$seed" --out "$out/sim$seed" > /dev/null
  runs=()
  for v in "${variants[@]}"; do
    name="${v%%|*}"; flags="${v#*|}"
    if [[ -n "${ONLY:-}" && ! "$name" =~ $ONLY ]]; then continue; fi
    dir="$out/seed$seed-$(echo "$name" | tr -c 'a-z0-9' '_')"
    # shellcheck disable=SC2086
    { time nice -n "${NICE:-0}" "$GAZEMAP" evaluate --frames "$out/sim$seed/frames.csv" \
      --markers "$out/sim$seed/markers.json" --out "$dir" $flags > "$dir.txt"; } 2> "$dir.time"
    read -r wall user sys < <(tail -1 "$dir.time")
    printf 'seed %s, %s: %.1f s wall, %.1f s CPU\n' "$seed" "$name" "$wall" "$(echo "$user + $sys" | bc)"
    runs+=("$name=$dir")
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
  if [[ ${#runs[@]} -gt 0 ]]; then
    "$TRADEOFF" "$out/tradeoff-$seed" "${runs[@]}" > /dev/null
  fi
done

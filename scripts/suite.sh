#!/usr/bin/env bash
# Benchmark suite (issue 8, docs/eval.md): CFD ground truth for the sample cities, `geowind eval`
# on each, the corridor study on city A, and results/suite/REPORT.md with every table and the
# paper's numbers beside ours. Resumable: finished CFD fields and eval rows are kept, an
# interrupted CFD resumes from its checkpoint; rerun the same command to continue.
#
#   bash scripts/suite.sh                      # everything (many hours of CFD on a laptop)
#   SUITE_CASES="ci_4_270" MISSIONS=16 INITS=3 bash scripts/suite.sh   # a quick check
#   SUITE_CASES="hs_4_270 hi_4_270" MISSIONS=128 CORRIDOR_CITY="" bash scripts/suite.sh
#
# Cities: the sample cities data/cities/{A..E,ci}.npy, real districts (rotterdam, berlin,
# brussels: imported with `geowind city import --cell 4` from REAL_CITIES, default
# ../shared/data/real-cities, docs/import.md), and held-out 480 m cities h* that the
# suite synthesizes itself into OUT/cities (`geowind city synth`, seeds 4001-4005, which neither
# the training set (2101-2124, 2901-2903) nor the sample cities (1001-1006) use): hs suburban,
# hi irregular, hx mixed, hm midrise-grid, hd dense-highrise. A 480 m city's CFD takes 10-20
# min on 2 cores against hours for a 1.2 km one, so they give held-out verdicts on a laptop.
#
# Environment: SUITE_CASES (space-separated CITY_SPEED_DIR names, CITY one of data/cities/*, a
# real district or h*), REAL_CITIES (the folder of the real-city files),
# MISSIONS (256), INITS (10), METHODS (gt,ours,profile,agnostic), CORRIDOR_CITY (A; "" skips the
# corridor study), THREADS (all cores), OUT (results/suite), CFD_JOBS (1: the CFD fields one
# at a time on THREADS threads; N > 1: all fields first, N at a time on THREADS / N threads
# each, which gives more fields per hour because the CFD's parallel efficiency is below 1;
# the fields are the same either way), REPLAN_OURS (1: evaluations whose ours planned in the
# full field plan ours again in corridor predictions, keeping the other methods' rows),
# GEOWIND (a built binary to use instead of building target/release/geowind, e.g. a copy that
# keeps running while the checkout is edited).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-results/suite}
MISSIONS=${MISSIONS:-256}
INITS=${INITS:-10}
METHODS=${METHODS:-gt,ours,profile,agnostic}
CASES=${SUITE_CASES:-"hs_4_270 hi_4_270 hx_4_270 hs_8_270 hm_4_270 hs_4_225 hs_2_270 hi_4_225 hi_4_300 hd_4_270 hm_8_270 hi_8_270 rotterdam_4_270 brussels_4_270 berlin_4_270 A_4_270 A_2_270 A_8_270 B_4_270 C_4_270 D_4_270 E_4_270 A_4_225"}
CORRIDOR_CITY=${CORRIDOR_CITY-A}
T=()
[ -n "${THREADS:-}" ] && T=(--threads "$THREADS")
G=${GEOWIND:-target/release/geowind}
[ -n "${GEOWIND:-}" ] || cargo build --release --quiet
mkdir -p "$OUT/cfd" "$OUT/eval" "$OUT/corridor" "$OUT/logs" "$OUT/cities"
# shellcheck source=scripts/lib.sh
. scripts/lib.sh
echo "suite: start $(stamp)" | tee -a "$OUT/logs/suite.log"

# The height map of suite city $1: a sample city, a real district imported from REAL_CITIES on
# first use, or a held-out 480 m city made on first use.
city_npy() {
  if [ -f "data/cities/$1.npy" ]; then echo "data/cities/$1.npy"; return; fi
  local real=""
  case $1 in
    rotterdam) real=rotterdam-delfshaven.city.json ;;
    berlin) real=berlin-prenzlauerberg-osm.geojson ;;
    brussels) real=brussels-place-saint-jean-osm.geojson ;;
  esac
  if [ -n "$real" ]; then
    local f="$OUT/cities/$1.npy" src="${REAL_CITIES:-../shared/data/real-cities}/$real"
    if [ ! -f "$f" ]; then
      # Status 2: an optional input is missing, and the suite skips the case.
      [ -f "$src" ] || { echo "suite: city $1 needs $src (set REAL_CITIES to its folder)" >&2; return 2; }
      "$G" city import "$src" --cell 4 --out "$f" >&2
    fi
    echo "$f"; return
  fi
  local style seed
  case $1 in
    hs) style=suburban seed=4003 ;;
    hi) style=irregular seed=4004 ;;
    hx) style=mixed seed=4005 ;;
    hm) style=midrise-grid seed=4001 ;;
    hd) style=dense-highrise seed=4002 ;;
    *) echo "suite: no city $1 (data/cities/$1.npy, one of hs hi hx hm hd, or rotterdam berlin brussels)" >&2; return 1 ;;
  esac
  local f="$OUT/cities/$1.npy"
  [ -f "$f" ] || "$G" city synth --style "$style" --size 480 --seed "$seed" --out "$f" >&2
  echo "$f"
}

# Whether suite city $1 is a real district whose file is missing (status 2 of city_npy): its
# cases are skipped. An unknown city ends the run.
missing_city() {
  local status=0
  city_npy "$1" > /dev/null || status=$?
  [ "$status" -ne 2 ] || return 0
  [ "$status" -eq 0 ] || exit 1
  return 1
}

cfd() { # name city speed dir
  local city
  city=$(city_npy "$2") || exit 1
  cached_cfd "$OUT/cfd/$1.npy" "$city" "$3" "$4" "$OUT/logs/suite.log"
}

evaluate() { # dir city name speed dir corridor
  echo "suite: eval $1 start $(stamp)" | tee -a "$OUT/logs/suite.log"
  local city
  city=$(city_npy "$2") || exit 1
  # An evaluation begun before ours planned in each mission's corridor prediction (its
  # run.json records no ours_wind, or "full") is continued the way it began, in the full
  # field; with REPLAN_OURS=1 its ours rows are planned again in corridor predictions
  # (`--replan ours`) and its other rows are kept.
  local ours=(--ours-wind corridor)
  if [ -f "$1/run.json" ] && ! grep -q '"ours_wind": "corridor"' "$1/run.json"; then
    if [ "${REPLAN_OURS:-0}" = 1 ]; then
      ours=(--ours-wind corridor --replan ours)
    else
      ours=(--ours-wind full)
    fi
  fi
  "$G" "${T[@]}" eval --city "$city" --cfd "$OUT/cfd/$3.npy" --wind "$4,$5" \
    --missions "$MISSIONS" --inits "$INITS" --methods "$METHODS" --corridor "$6" --out "$1" \
    "${ours[@]}" > "$1.stdout.md"
  echo "suite: eval $1 end $(stamp)" | tee -a "$OUT/logs/suite.log"
}

CFD_JOBS=${CFD_JOBS:-1}
if [ "$CFD_JOBS" -gt 1 ]; then
  per=$(( ${THREADS:-$(nproc)} / CFD_JOBS ))
  [ "$per" -ge 1 ] || per=1
  for c in $CASES; do
    IFS=_ read -r city speed dir <<<"$c"
    ! missing_city "$city" || continue # the loop below says it is skipped
    ( T=(--threads "$per"); cfd "$c" "$city" "$speed" "$dir" ) &
    while [ "$(jobs -rp | wc -l)" -ge "$CFD_JOBS" ]; do wait -n; done
  done
  while [ "$(jobs -rp | wc -l)" -gt 0 ]; do wait -n; done
fi

for c in $CASES; do
  IFS=_ read -r city speed dir <<<"$c"
  if missing_city "$city"; then
    echo "suite: skipped $c: its city file is missing" | tee -a "$OUT/logs/suite.log"
    continue
  fi
  cfd "$c" "$city" "$speed" "$dir"
  evaluate "$OUT/eval/$c" "$city" "$c" "$speed" "$dir" 0.2
done

if [ -n "$CORRIDOR_CITY" ]; then
  c="${CORRIDOR_CITY}_4_270"
  cfd "$c" "$CORRIDOR_CITY" 4 270
  for r in full 0.5 0.2 0.1; do
    evaluate "$OUT/corridor/${c}_r$r" "$CORRIDOR_CITY" "$c" 4 270 "$r"
  done
fi

python3 scripts/suite_report.py --out "$OUT" --cases "$CASES" --corridor-case "${CORRIDOR_CITY:+${CORRIDOR_CITY}_4_270}"
echo "suite: end $(stamp); report $OUT/REPORT.md" | tee -a "$OUT/logs/suite.log"

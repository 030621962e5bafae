#!/usr/bin/env bash
# Feature-computation benchmark: per-stage wall time and peak memory for one city (default:
# sample city A, 300 × 300 × 100 cells), best of REPEATS runs, at 1 and at all threads.
# Usage: bash bench/features.sh [CITY.npy] [REPEATS]
set -euo pipefail
cd "$(dirname "$0")/.."
city=${1:-data/cities/A.npy}
repeats=${2:-3}
cargo build --release --quiet
bin=target/release/geowind
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
echo "load:    $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min; other work on the machine skews timings)"
for threads in 1 "$(nproc)"; do
  best=""
  best_total=1e9
  for _ in $(seq "$repeats"); do
    out=$("$bin" features --city "$city" --wind 4,270 --timings --threads "$threads" 2>&1)
    total=$(echo "$out" | awk '/ total /{print $2}')
    if awk -v a="$total" -v b="$best_total" 'BEGIN{exit !(a < b)}'; then
      best_total=$total
      best=$out
    fi
  done
  echo
  echo "== $city, --threads $threads, best of $repeats =="
  echo "$best" | grep -E '^features:|^  '
done

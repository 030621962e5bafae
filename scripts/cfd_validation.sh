#!/usr/bin/env bash
# CFD self-consistency validation on the CI city (docs/cfd-validation.md): seed noise floor,
# yaw symmetry (city turned 90° CCW, wind 270° → 180°) and speed similarity (2 and 8 vs 4 m/s).
# Run from the repository root after `cargo build --release`. Five CFD runs, a few minutes each
# on 2 cores; fields go to out/validation_vN/ (ignored; N the solver version, so fields of an
# older solver are never reused). THREADS=N overrides --threads 2.
set -euo pipefail
# shellcheck source=scripts/lib.sh
. scripts/lib.sh
G=target/release/geowind
V=out/validation_v$(solver_version)
T=${THREADS:-2}
mkdir -p "$V"
"$G" cfd-validate rotate-city --city data/cities/ci.npy --quarter-turns 1 --out "$V/ci_rot90.npy"
run() { # city wind seed name
  [ -f "$V/$4.npy" ] && [ "$(field_solver_version "$V/$4.npy")" = "$(solver_version)" ] && return 0
  echo "== $4: start $(date -u +%T), load $(cut -d' ' -f1-3 /proc/loadavg)"
  "$G" --threads "$T" cfd --city "$1" --wind "$2" --seed "$3" --out "$V/$4.npy" --quiet
  echo "== $4: end $(date -u +%T), load $(cut -d' ' -f1-3 /proc/loadavg)"
}
run data/cities/ci.npy 4,270 1 ci_4_270_s1
run "$V/ci_rot90.npy" 4,180 1 rot_4_180_s1
run data/cities/ci.npy 4,270 2 ci_4_270_s2
run data/cities/ci.npy 8,270 1 ci_8_270_s1
run data/cities/ci.npy 2,270 1 ci_2_270_s1
check() { echo "== $1"; shift; "$G" cfd-validate compare "$@"; }
check "noise floor (seed 2 vs seed 1)" --a "$V/ci_4_270_s2.npy" --b "$V/ci_4_270_s1.npy"
check "yaw symmetry (rotated back vs unrotated)" --a "$V/rot_4_180_s1.npy" --a-quarter-turns 1 --b "$V/ci_4_270_s1.npy"
check "speed similarity 2 vs 4 m/s" --a "$V/ci_2_270_s1.npy" --b "$V/ci_4_270_s1.npy"
check "speed similarity 8 vs 4 m/s" --a "$V/ci_8_270_s1.npy" --b "$V/ci_4_270_s1.npy"

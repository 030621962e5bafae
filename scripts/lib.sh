# Shared by scripts/suite.sh and scripts/accuracy.sh (sourced, not run).
#
# Needs: G (the geowind binary) and T (an array, e.g. (--threads 2) or ()).

stamp() { date -u +%FT%TZ; }

# The solver version of this checkout (src/cfd/mod.rs), the oldest version whose fields it
# reproduces (LABEL_VERSION), and the solver version of a field's sidecar.
solver_version() { sed -n 's/^pub const SOLVER_VERSION: u32 = \([0-9]*\);/\1/p' src/cfd/mod.rs; }
label_version() { sed -n 's/^pub const LABEL_VERSION: u32 = \([0-9]*\);/\1/p' src/cfd/mod.rs; }
field_solver_version() {
  python3 -c 'import json,sys; print(json.load(open(sys.argv[1])).get("cfd", {}).get("solver_version", 0))' \
    "${1%.npy}.json" 2>/dev/null || echo 0
}

# cached_cfd OUT_NPY CITY SPEED DIR LOG [extra geowind cfd flags…]
# The CFD field of data/cities/CITY.npy (or of CITY itself when it is a path ending in .npy) at
# SPEED m/s from DIR degrees, written to OUT_NPY unless
# it is there already from a solver version LABEL_VERSION..SOLVER_VERSION (a field of another
# version is moved aside to OUT.vN.npy and recomputed); an interrupted run resumes from OUT_NPY's checkpoint. Start and
# end are logged to stdout and appended to LOG.
cached_cfd() {
  local f=$1 city=$2 speed=$3 dir=$4 log=$5
  shift 5
  if [ -f "$f" ]; then
    local have want
    have=$(field_solver_version "$f")
    want=$(solver_version)
    [ "$have" -ge "$(label_version)" ] && [ "$have" -le "$want" ] && return 0
    echo "cfd $(basename "$f"): solver version $have, this checkout's is $want: recomputing" | tee -a "$log"
    mv "$f" "${f%.npy}.v$have.npy"
    mv "${f%.npy}.json" "${f%.npy}.v$have.json" 2>/dev/null || true
  fi
  local resume=()
  [ -f "${f%.npy}.ckpt" ] && resume=(--resume)
  local name
  name=$(basename "${f%.npy}")
  echo "cfd $name start $(stamp)" | tee -a "$log"
  local city_npy="data/cities/$city.npy"
  [[ "$city" == *.npy ]] && city_npy=$city
  "$G" "${T[@]}" cfd --city "$city_npy" --wind "$speed,$dir" --out "$f" \
    "${resume[@]}" "$@"
  echo "cfd $name end $(stamp)" | tee -a "$log"
}

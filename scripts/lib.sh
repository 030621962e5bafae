# Shared by scripts/suite.sh and scripts/accuracy.sh (sourced, not run).
#
# Needs: G (the geowind binary) and T (an array, e.g. (--threads 2) or ()).

stamp() { date -u +%FT%TZ; }

# cached_cfd OUT_NPY CITY SPEED DIR LOG [extra geowind cfd flags…]
# The CFD field of data/cities/CITY.npy at SPEED m/s from DIR degrees, written to OUT_NPY unless
# it is there already; an interrupted run resumes from OUT_NPY's checkpoint. Start and end are
# logged to stdout and appended to LOG.
cached_cfd() {
  local f=$1 city=$2 speed=$3 dir=$4 log=$5
  shift 5
  [ -f "$f" ] && return 0
  local resume=()
  [ -f "${f%.npy}.ckpt" ] && resume=(--resume)
  local name
  name=$(basename "${f%.npy}")
  echo "cfd $name start $(stamp)" | tee -a "$log"
  "$G" "${T[@]}" cfd --city "data/cities/$city.npy" --wind "$speed,$dir" --out "$f" \
    "${resume[@]}" "$@"
  echo "cfd $name end $(stamp)" | tee -a "$log"
}

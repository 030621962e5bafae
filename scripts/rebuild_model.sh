#!/usr/bin/env bash
# Rebuild the shipped wind model from nothing (issue 6; train/README.md, "Rebuilding the shipped
# model from nothing"), one resumable command:
#
#   1. the training set: `geowind dataset build` (CFD of every city of configs/train.toml;
#      continues city by city and from each city's CFD checkpoint);
#   2. training: train/train.py (continues from the run's checkpoint; MAX_MINUTES stops it
#      cleanly, and the next call goes on);
#   3. export with the Rust-vs-PyTorch parity check: train/export.py --f16, and the dataset's
#      profile baseline copied beside the weights;
#   4. held-out accuracy in Rust (`geowind accuracy`, whole field, 4 m/s from 270°): the
#      dataset's val cities and the sample cities in HELDOUT, whose reference CFD is computed
#      once into CFD_DIR (shared with scripts/suite.sh, resumed when interrupted);
#   5. MODEL_CARD.md: train/model_card.py.
#
# Every step skips what is already done, so rerunning the same command after an interruption
# (or a session's end) continues where it stopped. Training does not start before the last
# city of the training set is built.
#
#   bash scripts/rebuild_model.sh                     # everything (days of CFD on 2 cores)
#   STOP_AFTER=dataset bash scripts/rebuild_model.sh  # only the training set
#
# Environment: CONFIG (configs/train.toml: its [dataset], [trainer] and [model] tables),
# TRAIN_CONFIG (CONFIG: the [trainer] and [model] tables used, e.g. configs/finetune_fetch.toml;
# when its trainer.init_from names a model, that model's profile.json is copied beside the new
# weights instead of the dataset's, so the profile baseline stays the one the model fine-tunes),
# DATASET (out/dataset), RUN (out/runs/default), MODEL (data/models/default), HELDOUT ("C A":
# the sample cities scored, whose CFD takes hours each; empty for none), CFD_DIR
# (results/suite/cfd), ACC_DIR (out/acc), THREADS (2), JOBS (2: cities built at a time),
# HELDOUT_CROPS (e.g. "A:480": the central 480 m square of sample city A, cut by
# scripts/crop_city.py into out/crops/ and simulated as a city of its own; empty for none),
# STATUS (the model card's status line), MAX_MINUTES (training minutes per call; empty = to the end), STOP_AFTER (dataset, train,
# export or accuracy), LIMIT (build and train on only the first LIMIT cities of the config's
# list: a prefix, which is how the shipped model of 21 Dec 2026 was made, MODEL_CARD.md).
set -euo pipefail
cd "$(dirname "$0")/.."
CONFIG=${CONFIG:-configs/train.toml}
TRAIN_CONFIG=${TRAIN_CONFIG:-$CONFIG}
DATASET=${DATASET:-out/dataset}
RUN=${RUN:-out/runs/default}
MODEL=${MODEL:-data/models/default}
HELDOUT=${HELDOUT-"C A"}
HELDOUT_CROPS=${HELDOUT_CROPS:-}
STATUS=${STATUS:-}
CFD_DIR=${CFD_DIR:-results/suite/cfd}
ACC_DIR=${ACC_DIR:-out/acc}
THREADS=${THREADS:-2}
JOBS=${JOBS:-2}
MAX_MINUTES=${MAX_MINUTES:-}
STOP_AFTER=${STOP_AFTER:-}
LIMIT=${LIMIT:-}
limit=()
[ -n "$LIMIT" ] && limit=(--limit "$LIMIT")
T=(--threads "$THREADS")
G=target/release/geowind
cargo build --release --quiet
# shellcheck source=scripts/lib.sh
. scripts/lib.sh
LOG="$ACC_DIR/rebuild.log"
mkdir -p "$ACC_DIR" "$CFD_DIR"
say() { echo "rebuild_model: $* ($(stamp))" | tee -a "$LOG"; }
stop_after() { [ "$STOP_AFTER" = "$1" ] && { say "stopping after $1 (STOP_AFTER)"; exit 0; } || true; }

# 1. Training set. Returns when every city of the config is built (or fails with the reason).
say "dataset: building or continuing $DATASET"
"$G" "${T[@]}" dataset build --config "$CONFIG" --out "$DATASET" --jobs "$JOBS" "${limit[@]}"
stop_after dataset

# 2. Training, resumed from the run's checkpoint when there is one.
resume=()
[ -f "$RUN/checkpoint.pt" ] && resume=(--resume)
minutes=()
[ -n "$MAX_MINUTES" ] && minutes=(--max-minutes "$MAX_MINUTES")
say "train: $RUN ${resume[*]:-(new run)}"
python3 train/train.py --data "$DATASET" --out "$RUN" --config "$TRAIN_CONFIG" --threads "$THREADS" \
  "${resume[@]}" "${minutes[@]}"
# Finished when the log has every epoch of the [trainer] table.
if ! python3 - "$RUN/log.csv" "$TRAIN_CONFIG" <<'PY'
import csv, sys, tomllib
rows = list(csv.DictReader(open(sys.argv[1])))
epochs = tomllib.load(open(sys.argv[2], "rb"))["trainer"]["epochs"]
sys.exit(0 if rows and int(rows[-1]["epoch"]) >= epochs else 1)
PY
then
  say "train: stopped before the last epoch; run this script again to continue"
  exit 0
fi
stop_after train

# 3. Export (with the parity check) when the best checkpoint is newer than the weights.
if [ ! -f "$MODEL/weights.safetensors" ] || [ "$RUN/best.pt" -nt "$MODEL/weights.safetensors" ]; then
  say "export: $RUN/best.pt -> $MODEL"
  python3 train/export.py --run "$RUN" --out "$MODEL" --f16
  init_from=$(python3 -c 'import sys, tomllib; print(tomllib.load(open(sys.argv[1], "rb"))["trainer"].get("init_from", ""))' "$TRAIN_CONFIG")
  if [ -n "$init_from" ]; then
    cp "$init_from/profile.json" "$MODEL/profile.json"
  else
    cp "$DATASET/profile.json" "$MODEL/profile.json"
  fi
fi
stop_after export

# 4. Held-out accuracy: the dataset's val cities, then the sample cities in HELDOUT.
mapfile -t vals < <(python3 - "$DATASET/manifest.json" <<'PY'
import json, sys
for c in json.load(open(sys.argv[1]))["cities"]:
    if c["name"].startswith("val_"):
        print(c["name"])
PY
)
# score NAME CITY_NPY CFD_NPY: the whole-field accuracy of the model against that CFD, into
# ACC_DIR/NAME.json unless that is newer than both the weights and the CFD field.
accs=()
score() {
  local out="$ACC_DIR/$1.json"
  accs+=("$out")
  [ "$out" -nt "$MODEL/weights.safetensors" ] && [ "$out" -nt "$3" ] && return 0
  say "accuracy: $1"
  "$G" "${T[@]}" accuracy --city "$2" --cfd "$3" --wind 4,270 --model "$MODEL" --json "$out" \
    > /dev/null
}
for name in "${vals[@]}"; do
  score "$name" "$DATASET/cities/$name/city.npy" "$DATASET/cities/$name/cfd.npy"
done
for city in $HELDOUT; do
  f="$CFD_DIR/${city}_4_270.npy"
  cached_cfd "$f" "$city" 4 270 "$LOG" --quiet
  score "$city" "data/cities/$city.npy" "$f"
done
for spec in $HELDOUT_CROPS; do
  city=${spec%%:*}
  size=${spec##*:}
  crop="out/crops/$city$size.npy"
  [ -f "$crop" ] || python3 scripts/crop_city.py "data/cities/$city.npy" "$crop" --size "$size"
  f="$CFD_DIR/$city${size}_4_270.npy"
  cached_cfd "$f" "$crop" 4 270 "$LOG" --quiet
  score "$city$size" "$crop" "$f"
done
stop_after accuracy

# 5. The model card from the run, the folder and the accuracy files.
python3 train/model_card.py --run "$RUN" --model "$MODEL" --accuracy "${accs[@]}" --threads "$THREADS" \
  --status "$STATUS" --config "$CONFIG" --train-config "$TRAIN_CONFIG" --limit "$LIMIT"
say "done: $MODEL/MODEL_CARD.md"

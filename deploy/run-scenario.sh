#!/usr/bin/env bash
# One scenario through the whole chain on this machine: rendered by
# deckwatch-sim with ground truth, each camera replayed (full speed) by its
# own deckwatch-node process, merged by a deckwatch-aggregator over Zenoh on
# loopback, scored against the truth (table, JSON, PNG plot).
#
#   deploy/run-scenario.sh SCENARIO CAMERAS OUT [COVERED_X]
#
# SCENARIO: a Table 5.1 preset (t01…t13) or a scenario TOML; CAMERAS: e.g.
# `4,6` or `all`; OUT: output directory (replaced); COVERED_X: `A:B`, the
# stretch of deck (m) the cameras cover, for the score's coverage.
# Needs the release binaries (`cargo build --release`); deploy/demo.sh and
# deploy/eval.sh build them first. Env: DECKWATCH_ORT_LIB (ONNX Runtime
# library), DECKWATCH_PORT (Zenoh port on 127.0.0.1, default 17447),
# DECKWATCH_VEHICLE_MODEL, DECKWATCH_TIRE_MODEL (candidate ONNX models
# instead of the committed ones under models/), RENDER_ARGS (more
# `deckwatch-sim render` options, e.g. "--shutter rolling --readout-ms 20").
set -euo pipefail

if [ $# -lt 3 ]; then
  sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//' >&2
  exit 2
fi
SCENARIO="$1"
CAMERAS="$2"
OUT="$3"
COVERED="${4:-}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
ORT="${DECKWATCH_ORT_LIB:-$ROOT/.deps/onnxruntime/libonnxruntime.so.1.31.1}"
VEHICLE_MODEL="${DECKWATCH_VEHICLE_MODEL:-$ROOT/models/vehicle-det.onnx}"
TIRE_MODEL="${DECKWATCH_TIRE_MODEL:-$ROOT/models/tire-seg.onnx}"
PORT="${DECKWATCH_PORT:-17447}"
BIN="$ROOT/target/release"
step() { printf '\n== %s\n' "$*" >&2; }

for b in deckwatch-sim deckwatch-node deckwatch-aggregator; do
  [ -x "$BIN/$b" ] || { echo "error: $BIN/$b is missing: cargo build --release first" >&2; exit 2; }
done
[ -f "$ORT" ] || { echo "error: ONNX Runtime library $ORT is missing: run deploy/install-deps.sh or set DECKWATCH_ORT_LIB" >&2; exit 2; }

CAMS_ARG=()
if [ "$CAMERAS" != "all" ]; then CAMS_ARG=(--cameras "$CAMERAS"); fi
step "rendering $SCENARIO on cameras $CAMERAS into $OUT/render"
rm -rf "$OUT"
mkdir -p "$OUT"
read -r -a EXTRA <<< "${RENDER_ARGS:-}"
"$BIN/deckwatch-sim" render --scenario "$SCENARIO" "${CAMS_ARG[@]}" --png-every 30 "${EXTRA[@]}" --out "$OUT/render"

mapfile -t CAMS < <(cd "$OUT/render" && ls -d cam[0-9][0-9] | sort)
BRIDGE="$(sed -n 's/^bridge = "\(.*\)"/\1/p' "$OUT/render/${CAMS[0]}/camera.toml")"
LIST="$(printf '"%s", ' "${CAMS[@]}")"
cat > "$OUT/aggregator.toml" <<TOML
[aggregator]
bridge = "$BRIDGE"
cameras = [${LIST%, }]
out = "fused"
record_messages = true
[zenoh]
mode = "peer"
allow_plaintext = true   # loopback only: no TLS, no access control
listen = ["tcp/127.0.0.1:$PORT"]
[log]
format = "pretty"
TOML
for cam in "${CAMS[@]}"; do
  cat > "$OUT/node-$cam.toml" <<TOML
[node]
bridge = "$BRIDGE"
camera = "$cam"
[models]
vehicle = "$VEHICLE_MODEL"
tire = "$TIRE_MODEL"
onnxruntime = "$ORT"
[zenoh]
mode = "peer"
allow_plaintext = true   # loopback only: no TLS, no access control
connect = ["tcp/127.0.0.1:$PORT"]
[log]
format = "pretty"
summary_every_s = 5
TOML
  "$BIN/deckwatch-node" check-config "$OUT/node-$cam.toml" > /dev/null
done

step "aggregator on tcp/127.0.0.1:$PORT; replaying ${#CAMS[@]} camera(s) into as many nodes"
"$BIN/deckwatch-aggregator" run --config "$OUT/aggregator.toml" 2> "$OUT/aggregator.log" &
AGG=$!
trap 'kill $AGG 2>/dev/null || true' EXIT
pids=()
for cam in "${CAMS[@]}"; do
  "$BIN/deckwatch-node" replay --pace fast --config "$OUT/node-$cam.toml" \
    --stream "$OUT/render/$cam" 2> >(sed "s/^/[$cam] /" >&2) &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p"; done
sleep 1.5
kill -TERM $AGG
wait $AGG
trap - EXIT

step "score of $OUT/fused/tires.csv against the truth"
COVER_ARG=()
if [ -n "$COVERED" ]; then COVER_ARG=(--covered-x "$COVERED"); fi
"$BIN/deckwatch-aggregator" score --truth "$OUT/render/truth.csv" \
  --output "$OUT/fused/tires.csv" "${COVER_ARG[@]}" --json "$OUT/score.json" --plot "$OUT/score.png"
printf '\noutputs: %s/fused/ (tires.csv, passages.csv, passages.jsonl, passages/, messages.jsonl: the cameras'"'"' messages; journal.redb), %s/score.{json,png}; streams and previews in %s/render\n' \
  "$OUT" "$OUT" "$OUT" >&2

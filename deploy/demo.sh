#!/usr/bin/env bash
# The main job: Table 5.1 scenario t07 (one truck, 80 km/h eastward) rendered
# on cameras 4 (N shoulder) and 6 (S shoulder) with ground truth, replayed
# into two deckwatch-node processes, merged by a deckwatch-aggregator over
# Zenoh on loopback, and scored against the truth.
#
#   deploy/demo.sh [OUT]      (default out/demo-t07; `make demo` runs this)
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="${1:-$ROOT/out/demo-t07}"
ORT="${DECKWATCH_ORT_LIB:-$ROOT/.deps/onnxruntime/libonnxruntime.so.1.31.1}"
PORT="${DECKWATCH_DEMO_PORT:-17447}"
BIN="$ROOT/target/release"
step() { printf '\n== %s\n' "$*" >&2; }

step "building (release; the first build takes several minutes)"
cargo build --release --locked -p deckwatch-sim -p deckwatch-node -p deckwatch-aggregator \
  --bin deckwatch-sim --bin deckwatch-node --bin deckwatch-aggregator

step "rendering t07 on cameras 4 and 6 into $OUT/render"
rm -rf "$OUT"
mkdir -p "$OUT"
"$BIN/deckwatch-sim" render --scenario t07 --cameras 4,6 --png-every 30 --out "$OUT/render"

BRIDGE="$(sed -n 's/^bridge = "\(.*\)"/\1/p' "$OUT/render/cam04/camera.toml")"
cat > "$OUT/aggregator.toml" <<TOML
[aggregator]
bridge = "$BRIDGE"
cameras = ["cam04", "cam06"]
out = "fused"
[zenoh]
mode = "peer"
listen = ["tcp/127.0.0.1:$PORT"]
[log]
format = "pretty"
TOML
for cam in cam04 cam06; do
  cat > "$OUT/node-$cam.toml" <<TOML
[node]
bridge = "$BRIDGE"
camera = "$cam"
[models]
vehicle = "$ROOT/models/vehicle-det.onnx"
tire = "$ROOT/models/tire-seg.onnx"
onnxruntime = "$ORT"
[zenoh]
mode = "peer"
connect = ["tcp/127.0.0.1:$PORT"]
[log]
format = "pretty"
summary_every_s = 2
TOML
  "$BIN/deckwatch-node" check-config "$OUT/node-$cam.toml" > /dev/null
done

step "aggregator on tcp/127.0.0.1:$PORT; replaying both cameras into two nodes"
"$BIN/deckwatch-aggregator" run --config "$OUT/aggregator.toml" 2> "$OUT/aggregator.log" &
AGG=$!
trap 'kill $AGG 2>/dev/null || true' EXIT
pids=()
for cam in cam04 cam06; do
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
"$BIN/deckwatch-aggregator" score --truth "$OUT/render/truth.csv" \
  --output "$OUT/fused/tires.csv" --json "$OUT/score.json"
printf '\noutputs: %s/fused/{tires,passages}.csv, %s/score.json; streams and previews in %s/render\n' "$OUT" "$OUT" "$OUT"

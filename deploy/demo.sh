#!/usr/bin/env bash
# The main job: Table 5.1 scenario t07 (one truck, 80 km/h eastward) rendered
# on cameras 4 (N shoulder) and 6 (S shoulder) with ground truth, replayed
# into two deckwatch-node processes, merged by a deckwatch-aggregator over
# Zenoh on loopback, and scored against the truth (deploy/run-scenario.sh).
#
#   deploy/demo.sh [OUT]      (default out/demo-t07; `make demo` runs this)
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="${1:-$ROOT/out/demo-t07}"
export DECKWATCH_PORT="${DECKWATCH_DEMO_PORT:-${DECKWATCH_PORT:-17447}}"

printf '\n== building (release; the first build takes several minutes)\n' >&2
cargo build --release --locked -p deckwatch-sim -p deckwatch-node -p deckwatch-aggregator \
  --bin deckwatch-sim --bin deckwatch-node --bin deckwatch-aggregator

exec "$ROOT/deploy/run-scenario.sh" t07 4,6 "$OUT"

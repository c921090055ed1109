#!/usr/bin/env bash
# EVAL.md: every Table 5.1 scenario on all 16 cameras through the whole
# chain (deploy/run-scenario.sh: render → 16 nodes → aggregator over Zenoh
# → score), one row per scenario, and the plot of t07 (thesis Fig. 5.9).
# Hours on a 2-core machine (the slow scenarios are minutes of video on 16
# cameras); not part of CI.
#
#   deploy/eval.sh [OUT]        (default out/eval; writes EVAL.md and
#                                EVAL-t07.png at the repository root)
#
# Env: SCENARIOS="t07 t09" to run some only, "" for none (EVAL.md then lists those,
# keeps the previous EVAL.md's rows of the rest, naming them as kept, and
# names as not run any it has no row of); CAMERAS (default all); COVERED, the stretch
# of deck scored (`A:B` in m; default 0:122, the deck, with all cameras,
# the whole run otherwise: the approaches are no camera's); KEEP=1 keeps every
# scenario's renders (large); REPORT_ONLY=1 writes EVAL.md from the
# scenarios already in OUT (each row names the commit it was run on);
# with RESCORE=1 too, their fused outputs are scored again first by this
# checkout's `deckwatch-aggregator score` (the score changed, the runs
# did not); with REMERGE=1 too, the cameras' messages each run recorded
# (fused/messages.jsonl) are first merged again by this checkout's
# `deckwatch-aggregator merge` (the merge changed, the nodes did not; the
# row then names both commits). ROLLING (default "t07 t11"; empty: none):
# scenarios also rendered under a rolling shutter of READOUT_MS (default
# 20) ms readout into OUT/rolling-<s>, and scored twice: as run, each
# tire point at its own row's time, and with the same messages merged
# again with every point at its frame's time (their `time_ns` dropped:
# what a node that ignores the rolling shutter sends), in
# OUT/rolling-<s>/frame-time.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="${1:-$ROOT/out/eval}"
SCENARIOS="${SCENARIOS-t01 t02 t03 t04 t05 t06 t07 t08 t09 t10 t11 t12 t13}"
CAMERAS="${CAMERAS:-all}"
if [ "$CAMERAS" = all ]; then COVERED="${COVERED-0:122}"; else COVERED="${COVERED:-}"; fi
COVER_ARG=()
if [ -n "$COVERED" ]; then COVER_ARG=(--covered-x "$COVERED"); fi
ROLLING="${ROLLING-t07 t11}"
READOUT_MS="${READOUT_MS:-20}"
AGG="$ROOT/target/release/deckwatch-aggregator"

# The messages of run directory $1 merged again with every tire at its
# frame's time, into $1/frame-time, and scored.
at_frame_time() {
  local run="$1" ft="$1/frame-time"
  rm -rf "$ft"
  mkdir -p "$ft"
  cp "$run/aggregator.toml" "$ft/"
  python3 - "$run/fused/messages.jsonl" "$ft/messages.jsonl" <<'PY'
import json, sys
with open(sys.argv[1]) as src, open(sys.argv[2], "w") as dst:
    for line in src:
        m = json.loads(line)
        for v in m.get("vehicles", []):
            for t in v.get("tires", []):
                t.pop("time_ns", None)
        dst.write(json.dumps(m, separators=(",", ":")) + "\n")
PY
  "$AGG" merge --config "$ft/aggregator.toml" --messages "$ft/messages.jsonl" > "$ft/merge.log" 2>&1
  "$AGG" score --truth "$run/render/truth.csv" --output "$ft/fused/tires.csv" "${COVER_ARG[@]}" \
    --json "$ft/score.json" > "$ft/score.log" 2>&1
}

printf '\n== building (release)\n' >&2
cargo build --release --locked -p deckwatch-sim -p deckwatch-node -p deckwatch-aggregator \
  --bin deckwatch-sim --bin deckwatch-node --bin deckwatch-aggregator
mkdir -p "$OUT"
[ "${REPORT_ONLY:-0}" = 1 ] || for s in $SCENARIOS; do
  start=$(date +%s)
  "$ROOT/deploy/run-scenario.sh" "$s" "$CAMERAS" "$OUT/$s" "$COVERED" 2> "$OUT/$s.log" || {
    echo "error: $s failed; see $OUT/$s.log" >&2
    exit 1
  }
  echo "$(( $(date +%s) - start ))" > "$OUT/$s/wall_s"
  git -C "$ROOT" rev-parse --short HEAD > "$OUT/$s/commit"
  grep -E "^(vehicles|per-frame|coverage|identity)" "$OUT/$s.log" >&2 || true
  printf '== %s done in %s s\n' "$s" "$(cat "$OUT/$s/wall_s")" >&2
  if [ "$s" = t07 ]; then cp "$OUT/$s/score.png" "$ROOT/EVAL-t07.png"; fi
  if [ "${KEEP:-0}" != 1 ]; then rm -rf "$OUT/$s/render/cam"*; fi
done
[ "${REPORT_ONLY:-0}" = 1 ] || for s in $ROLLING; do
  start=$(date +%s)
  run="$OUT/rolling-$s"
  RENDER_ARGS="--shutter rolling --readout-ms $READOUT_MS" \
    "$ROOT/deploy/run-scenario.sh" "$s" "$CAMERAS" "$run" "$COVERED" 2> "$run.log" || {
    echo "error: $s under a rolling shutter failed; see $run.log" >&2
    exit 1
  }
  echo "$(( $(date +%s) - start ))" > "$run/wall_s"
  git -C "$ROOT" rev-parse --short HEAD > "$run/commit"
  echo "$READOUT_MS" > "$run/readout_ms"
  at_frame_time "$run" || { echo "error: merging $run at frame times failed; see $run/frame-time/" >&2; exit 1; }
  printf '== %s under a rolling shutter done in %s s\n' "$s" "$(cat "$run/wall_s")" >&2
  if [ "${KEEP:-0}" != 1 ]; then rm -rf "$run/render/cam"*; fi
done

if [ "${REPORT_ONLY:-0}" = 1 ] && [ "${REMERGE:-0}" = 1 ]; then
  for s in $SCENARIOS; do
    f="$OUT/$s/fused"
    [ -f "$f/messages.jsonl" ] || { echo "error: $f/messages.jsonl is missing: run $s again" >&2; exit 1; }
    rm -rf "$f/passages" "$f/tires.csv" "$f/passages.csv" "$f/passages.jsonl"
    "$ROOT/target/release/deckwatch-aggregator" merge --config "$OUT/$s/aggregator.toml" \
      --messages "$f/messages.jsonl" > "$OUT/$s/remerge.log" 2>&1 || {
      echo "error: merging $s again failed; see $OUT/$s/remerge.log" >&2
      exit 1
    }
    git -C "$ROOT" rev-parse --short HEAD > "$OUT/$s/merge_commit"
  done
  RESCORE=1
fi
if [ "${REPORT_ONLY:-0}" = 1 ] && [ "${RESCORE:-0}" = 1 ]; then
  for s in $SCENARIOS; do
    "$ROOT/target/release/deckwatch-aggregator" score --truth "$OUT/$s/render/truth.csv" \
      --output "$OUT/$s/fused/tires.csv" "${COVER_ARG[@]}" --json "$OUT/$s/score.json" \
      --plot "$OUT/$s/score.png" > "$OUT/$s/rescore.log" 2>&1 || {
      echo "error: scoring $s failed; see $OUT/$s/rescore.log" >&2
      exit 1
    }
    if [ "$s" = t07 ]; then cp "$OUT/$s/score.png" "$ROOT/EVAL-t07.png"; fi
  done
fi

ROLLING="$ROLLING" python3 - "$OUT" "$ROOT/EVAL.md" "$CAMERAS" "${COVERED:-whole run}" $SCENARIOS <<'PY'
import json, os, pathlib, re, subprocess, sys
out, md, cameras, covered, names = (pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]),
                                    sys.argv[3], sys.argv[4], sys.argv[5:])
rolling = os.environ.get("ROLLING", "").split()
root = md.parent
desc = {}
for line in subprocess.run([str(root / "target/release/deckwatch-sim"), "list"],
                           capture_output=True, text=True).stdout.splitlines():
    parts = line.split(None, 1)
    if len(parts) == 2 and re.fullmatch(r"t\d\d", parts[0]):
        desc[parts[0]] = re.sub(r"\s{2,}\d+ frames.*$", "", parts[1]).strip()
head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                      capture_output=True, text=True).stdout.strip()
rows, commits = [], set()
for n in names:
    s = json.loads((out / n / "score.json").read_text())
    wall = (out / n / "wall_s").read_text().strip()
    c = out / n / "commit"
    run_commit = c.read_text().strip() if c.exists() else head
    mc = out / n / "merge_commit"
    if mc.exists() and mc.read_text().strip() != run_commit:
        run_commit = f"{run_commit}, merged again at {mc.read_text().strip()}"
    commits.add(run_commit)
    cm = lambda k: f"{100 * s[k]:.1f}"
    honest = f"{100 * s['in_ellipse_90']:.1f}" if "in_ellipse_90" in s else "–"
    rows.append(f"| {n} | {desc.get(n, '')} | {s['truth_vehicles']} | {s['output_vehicles']} | "
                f"{s['identity_switches']} | {100 * s['coverage']:.1f} | {cm('p50_m')} | {cm('p95_m')} | "
                f"{cm('max_m')} | {cm('rms_m')} | {honest} | {wall} | `{run_commit}` |")
commit = ", ".join(sorted(commits)) or head
scope = ("on X = {} to {} m, the times a vehicle is wholly there".format(*covered.split(":", 1))
         if ":" in covered else "on the whole run")
# A scenario not run this time keeps its row of the previous EVAL.md (its
# commit column says what made it), so the table can be brought up to date
# a few scenarios at a time.
previous = {}
if md.exists():
    for line in md.read_text().splitlines():
        m = re.match(r"\| (t\d\d) \| (?!\d+(\.\d+)? ms \|)", line)
        if m:
            previous[m.group(1)] = line
kept = [n for n in sorted(desc) if n not in names and n in previous]
missing = [n for n in sorted(desc) if n not in names and n not in previous]
order = {n: i for i, n in enumerate(sorted(desc))}
rows = [r for _, r in sorted(zip(names + kept, rows + [previous[n] for n in kept]),
                             key=lambda x: order.get(x[0], len(order)))]
not_run = ""
if kept:
    not_run += ("\nKept from the previous EVAL.md (not run this time; see their commit): "
                + ", ".join(kept) + ".\n")
if missing:
    not_run += "\nNot in this run: " + ", ".join(missing) + ".\n"
# The rolling-shutter rows: this run's, else the previous EVAL.md's.
rolling_rows = {}
for line in (md.read_text().splitlines() if md.exists() else []):
    m = re.match(r"\| (t\d\d) \| (\d+(\.\d+)?) ms \|", line)
    if m:
        rolling_rows[m.group(1)] = line
for n in rolling:
    run = out / f"rolling-{n}"
    if not (run / "score.json").exists():
        continue
    row, ft = (json.loads((p / "score.json").read_text()) for p in (run, run / "frame-time"))
    three = lambda s: " / ".join(f"{100 * s[k]:.1f}" for k in ("p50_m", "p95_m", "max_m"))
    ell = lambda s: f"{100 * s['in_ellipse_90']:.1f}"
    rolling_rows[n] = (f"| {n} | {(run / 'readout_ms').read_text().strip()} ms | {three(row)} | {ell(row)} | "
                       f"{three(ft)} | {ell(ft)} | {(run / 'wall_s').read_text().strip()} | "
                       f"`{(run / 'commit').read_text().strip()}` |")
rolling_md = ""
if rolling_rows:
    rolling_md = """
## Under a rolling shutter

The same chain with every camera's rows exposed one after another
(`deckwatch-sim render --shutter rolling --readout-ms MS`, the timing in
each `camera.toml`'s `[sensor]`): the nodes stamp each tire point with its
own row's time. The same recorded messages, merged again with every point
at its frame's time (the points' `time_ns` dropped: what a node that
ignores the rolling shutter would send), give the second set of errors.
Per-frame maximum tire error p50 / p95 / max, cm.

| scenario | readout | each point at its row's time | in 90 % ellipse % | every point at its frame's time | in 90 % ellipse % | wall s | commit |
|---|---|---|---|---|---|---|---|
""" + "\n".join(rolling_rows[n] for n in sorted(rolling_rows)) + "\n"
plot = "![t07: per-frame maximum tire error against the truck's X](EVAL-t07.png)" \
    if (root / "EVAL-t07.png").exists() else "(t07 not in this run: no plot)"
md.write_text(f"""# Evaluation: Table 5.1 on the virtual test bridge

Produced by `deploy/eval.sh` (cameras: {cameras}; each row names the commit it was
run on, this run's `{commit}`): each
scenario rendered with ground truth (camera sway on), each camera replayed
at full speed by its own `deckwatch-node`, merged by `deckwatch-aggregator`
over Zenoh on loopback, scored by `deckwatch-aggregator score` {scope}. Errors are
the **per-frame maximum over the vehicle's tires** (the thesis's Fig. 5.9
measure), in cm; coverage is the share of truth frames with every tire of
a vehicle estimated; "in 90 % ellipse" is the share of all tire points
whose error lies within the 90 % ellipse of their published σX, σY (about
90 when the σ are honest); wall time is the whole scenario on this
machine.

| scenario | description | truth vehicles | output vehicles | id switches | coverage % | p50 | p95 | max | RMS (all tires) | in 90 % ellipse % | wall s | commit |
|---|---|---|---|---|---|---|---|---|---|---|---|---|
""" + "\n".join(rows) + f"""
{not_run}{rolling_md}
The thesis (Fig. 5.9, test 7 only) reports a maximum of 33 cm for the same
measure, with a pretrained COCO detector and real-world trained tire model
on its Unity renders; the figure below is the same plot for `t07` here.

{plot}
""")
print(f"wrote {md}")
PY

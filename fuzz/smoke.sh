#!/usr/bin/env bash
# fuzz-smoke (`make fuzz-smoke`, in CI): builds the fuzz targets and runs
# each for FUZZ_SMOKE_SECONDS (default 30) on its committed corpus,
# failing on any crash, timeout or out-of-memory; `fuzz/smoke.sh build`
# only builds them. Installs cargo-fuzz (pinned) when missing. New inputs
# go to a scratch directory, never into fuzz/corpus; a crashing input
# stays in fuzz/artifacts/<target>/.
#
# Without AddressSanitizer (`--sanitizer none`): the workspace forbids
# unsafe code and the C of OpenH264 is not instrumented either way, so the
# sanitizer finds little a panic or libFuzzer's own limits do not, and its
# build of the dependencies takes 35-40 min on two cores instead of about
# 8. The long runs (fuzz/README.md) keep it.
set -euo pipefail
cd "$(dirname "$0")"

CARGO_FUZZ_VERSION=0.13.2
SECONDS_EACH=${FUZZ_SMOKE_SECONDS:-30}
start=$(date +%s)

if ! cargo fuzz --version 2>/dev/null | grep -qF "$CARGO_FUZZ_VERSION"; then
    echo "fuzz-smoke: installing cargo-fuzz $CARGO_FUZZ_VERSION"
    cargo install cargo-fuzz --version "$CARGO_FUZZ_VERSION" --locked
fi

# cargo-fuzz passes -Z flags (sanitizer, coverage instrumentation); this
# lets the stable toolchain take them.
export RUSTC_BOOTSTRAP=1

echo "fuzz-smoke: building the fuzz targets (fuzz/target)"
cargo fuzz build --sanitizer none
built=$(date +%s)
if [ "${1:-}" = build ]; then
    echo "fuzz-smoke: built in $((built - start)) s"
    exit 0
fi

scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
failed=()
printf '%-16s %12s %8s %8s  %s\n' target runs cov ft result
for t in $(cargo fuzz list); do
    mkdir -p "$scratch/$t" "corpus/$t"
    log="$scratch/$t.log"
    extra=()
    # The chain's operation sequences need room from the start.
    [ "$t" = chain ] && extra=(-max_len=32768 -len_control=0)
    if cargo fuzz run --sanitizer none "$t" "$scratch/$t" "corpus/$t" -- \
        -max_total_time="$SECONDS_EACH" -timeout=10 -rss_limit_mb=2048 \
        -print_final_stats=1 "${extra[@]}" >"$log" 2>&1; then
        result=ok
    else
        result="FAILED (log below)"
        failed+=("$t")
    fi
    runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
    ft=$(grep -o 'ft: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
    printf '%-16s %12s %8s %8s  %s\n' "$t" "${runs:-?}" "${cov:-?}" "${ft:-?}" "$result"
    if [ "$result" != ok ]; then
        tail -n 60 "$log"
    fi
done
end=$(date +%s)
echo "fuzz-smoke: build $((built - start)) s, runs $((end - built)) s, total $((end - start)) s"
if [ ${#failed[@]} -gt 0 ]; then
    echo "fuzz-smoke: FAILED: ${failed[*]} (inputs in fuzz/artifacts/)"
    exit 1
fi

#!/usr/bin/env bash
# Installs what building and testing deckwatch needs on Debian 12 beyond a
# Rust toolchain. Safe to run again: it installs only what is missing.
#
#   nasm      assembly paths of the bundled OpenH264 (optional: without it
#             the C paths are built, slower)
#   clang, libclang-dev   bindgen for the V4L2 capture back-end (`v4l`)
#   gpsd, gpsd-clients    a real gpsd and `gpsfake` for the GPS clock tests
#   fonts-dejavu-core     DejaVu Sans, the text of the score plot (`score --plot`)
#   rustfmt, clippy   toolchain components used by `make test`
#   ONNX Runtime      libonnxruntime.so from the PyPI wheel (onnxruntime
#             1.31.1, the API `ort` 2.0.0-rc.15 targets) into
#             .deps/onnxruntime/ of the repository; the node loads it at run
#             time from the path in its config (tests: $DECKWATCH_ORT_LIB)
set -uo pipefail

ORT_VERSION=1.31.1
ROOT="$(cd "$(dirname "$0")/.." && pwd)"

say() { printf 'install-deps: %s\n' "$*" >&2; }

if ! command -v cargo >/dev/null 2>&1; then
  say "cargo not found: install Rust (https://rustup.rs) first"
  exit 1
fi

apt_install() {
  local missing=()
  for pkg in "$@"; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  local sudo=""
  if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then sudo="sudo"; else
      say "not root and no sudo: please install ${missing[*]} yourself"
      return 1
    fi
  fi
  say "apt-get install ${missing[*]}"
  $sudo apt-get update -qq >/dev/null 2>&1 || true
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
}

if command -v apt-get >/dev/null 2>&1; then
  apt_install nasm || say "nasm not installed: OpenH264 builds without its assembly"
  apt_install clang libclang-dev || say "clang/libclang-dev not installed: the V4L2 back-end will not build"
  apt_install gpsd gpsd-clients || say "gpsd/gpsd-clients not installed: the gpsfake test will fail"
  apt_install fonts-dejavu-core || say "fonts-dejavu-core not installed: the score plot and its tests will fail (or set DECKWATCH_FONT)"
fi

if command -v rustup >/dev/null 2>&1; then
  for comp in rustfmt clippy; do
    rustup component list --installed 2>/dev/null | grep -q "^$comp" || rustup component add "$comp" >/dev/null 2>&1 || say "could not add $comp"
  done
fi
ort_lib="$ROOT/.deps/onnxruntime/libonnxruntime.so.$ORT_VERSION"
if [ ! -f "$ort_lib" ]; then
  say "fetching ONNX Runtime $ORT_VERSION (PyPI wheel onnxruntime==$ORT_VERSION)"
  tmp="$(mktemp -d)"
  if python3 -m pip download --quiet --no-deps --only-binary=:all: -d "$tmp" "onnxruntime==$ORT_VERSION" >/dev/null 2>&1; then
    mkdir -p "$(dirname "$ort_lib")"
    python3 - "$tmp" "$ort_lib" <<'PY'
import sys, zipfile, pathlib
wheel = next(pathlib.Path(sys.argv[1]).glob("onnxruntime-*.whl"))
with zipfile.ZipFile(wheel) as z:
    name = next(n for n in z.namelist() if n.startswith("onnxruntime/capi/libonnxruntime.so"))
    pathlib.Path(sys.argv[2]).write_bytes(z.read(name))
PY
  fi
  rm -rf "$tmp"
  [ -f "$ort_lib" ] || { say "could not fetch ONNX Runtime: inference tests will fail (need python3 -m pip and PyPI)"; exit 1; }
fi
exit 0

#!/usr/bin/env bash
# Installs what building and testing deckwatch needs on Debian 12 beyond a
# Rust toolchain. Safe to run again: it installs only what is missing.
#
#   nasm      assembly paths of the bundled OpenH264 (optional: without it
#             the C paths are built, slower)
#   rustfmt, clippy   toolchain components used by `make test`
set -uo pipefail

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
fi

if command -v rustup >/dev/null 2>&1; then
  for comp in rustfmt clippy; do
    rustup component list --installed 2>/dev/null | grep -q "^$comp" || rustup component add "$comp" >/dev/null 2>&1 || say "could not add $comp"
  done
fi
exit 0

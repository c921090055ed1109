#!/usr/bin/env bash
# Debian packages of deckwatch from binaries already built, as root:
#
#   deploy/deb.sh ARCH [OUTDIR]      ARCH: arm64 or amd64; OUTDIR: target/deb/
#
# writes OUTDIR/deckwatch-node_VERSION_ARCH.deb and
# OUTDIR/deckwatch-aggregator_VERSION_ARCH.deb (VERSION: the root
# Cargo.toml's [workspace.package] version), with dpkg-deb (no cargo-deb).
#
#   arm64: target/aarch64-unknown-linux-gnu/release/deckwatch-{node,aggregator}
#          and .deps/onnxruntime-aarch64/libonnxruntime.so.1.31.1 (`make pi`);
#   amd64: target/release/deckwatch-{node,aggregator} (cargo build --release)
#          and .deps/onnxruntime/libonnxruntime.so.1.31.1 (deploy/install-deps.sh).
#
# The binaries are stripped into the package (the files in target/ are only
# read). Where the Debian 13 build root of deploy/pi.sh exists ($PI_ROOT),
# the packaging tools run in it (aarch64-linux-gnu-strip, dpkg-shlibdeps
# against its arm64/amd64 libraries, dpkg-deb), with the work tree in its
# /tmp; otherwise on this machine, and Depends is derived from the ELF
# NEEDED entries. Safe to run again: the packages are written afresh.
# Check them with deploy/deb-test.sh (lintian, then an install test).
#
# Environment: PI_ROOT (default /var/cache/deckwatch/trixie),
# DEB_MAINTAINER (the Maintainer field), SOURCE_DATE_EPOCH (file and
# changelog dates; default: the last commit's).
set -euo pipefail

REPO="$(cd "$(dirname "$0")/.." && pwd)"
PI_ROOT="${PI_ROOT:-/var/cache/deckwatch/trixie}"
ORT_VERSION=1.31.1
ORT_NAME="libonnxruntime.so.$ORT_VERSION"
MAINTAINER="${DEB_MAINTAINER:-deckwatch maintainers <deckwatch@example.org>}"

say() { printf 'deb: %s\n' "$*" >&2; }
die() { say "$*"; exit 1; }
usage() { die "usage: deploy/deb.sh arm64|amd64 [OUTDIR]"; }

if [ $# -lt 1 ] || [ $# -gt 2 ]; then usage; fi
ARCH=$1
OUTDIR="${2:-$REPO/target/deb}"
case "$ARCH" in
  arm64)
    BIN_DIR=target/aarch64-unknown-linux-gnu/release
    BIN_HINT="make pi"
    ORT=.deps/onnxruntime-aarch64/$ORT_NAME
    ORT_HINT="make pi"
    ELF_MACHINE=AArch64
    STRIP=aarch64-linux-gnu-strip
    ;;
  amd64)
    BIN_DIR=target/release
    BIN_HINT="cargo build --release --locked -p deckwatch-node -p deckwatch-aggregator"
    ORT=.deps/onnxruntime/$ORT_NAME
    ORT_HINT="make deps"
    ELF_MACHINE=X86-64
    STRIP="strip"
    ;;
  *) usage ;;
esac
[ "$(id -u)" -eq 0 ] || die "needs root (chroot into $PI_ROOT, files owned by root)"

# --- inputs ---------------------------------------------------------------
need() { # FILE HINT
  [ -f "$REPO/$1" ] || die "missing $1: run \`$2\`"
}
for bin in deckwatch-node deckwatch-aggregator; do
  need "$BIN_DIR/$bin" "$BIN_HINT"
  machine="$(readelf -h "$REPO/$BIN_DIR/$bin" 2>/dev/null | sed -n 's/^ *Machine: *//p')"
  case "$machine" in
    *"$ELF_MACHINE"*) ;;
    *) die "$BIN_DIR/$bin is not an $ARCH executable (ELF machine: ${machine:-none}): rebuild it with \`$BIN_HINT\`" ;;
  esac
done
need "$ORT" "$ORT_HINT"
for f in models/vehicle-det.onnx models/tire-seg.onnx models/vehicle-det-int8.onnx \
  models/tire-seg-int8.onnx models/README.md \
  systemd/deckwatch-node@.service systemd/deckwatch-aggregator.service \
  deploy/node.toml deploy/aggregator.toml deploy/SECURITY.md \
  node/README.md aggregator/README.md Cargo.toml; do
  need "$f" "git checkout -- $f"
done

# [workspace.package] of the root Cargo.toml.
workspace_field() {
  awk -v key="$1" '
    /^\[/ { in_ws = ($0 == "[workspace.package]") }
    in_ws && $1 == key && $2 == "=" { v = $3; gsub(/"/, "", v); print v; exit }
  ' "$REPO/Cargo.toml"
}
VERSION="$(workspace_field version)"
LICENSE="$(workspace_field license)"
HOMEPAGE="$(workspace_field repository)"
[[ "$VERSION" =~ ^[0-9][0-9A-Za-z.+~-]*$ ]] \
  || die "Cargo.toml: [workspace.package] version \"$VERSION\" is not a Debian version"
[ -n "$LICENSE" ] || die "Cargo.toml: [workspace.package] has no license"
[ "$LICENSE" = Apache-2.0 ] \
  || die "Cargo.toml: license is now \"$LICENSE\": update the copyright file in deploy/deb.sh"

if [ -z "${SOURCE_DATE_EPOCH:-}" ]; then
  SOURCE_DATE_EPOCH="$(git -C "$REPO" log -1 --format=%ct 2>/dev/null || date +%s)"
fi
export SOURCE_DATE_EPOCH

# --- where the tools run ----------------------------------------------------
# In the build root when it has dpkg-deb (stage under its /tmp), else here.
if [ -x "$PI_ROOT/usr/bin/dpkg-deb" ]; then
  USE_ROOT=1
  mkdir -p "$PI_ROOT/tmp"
  WORK="$(mktemp -d "$PI_ROOT/tmp/deckwatch-deb.XXXXXX")"
  WORK_IN="${WORK#"$PI_ROOT"}"
else
  USE_ROOT=0
  WORK="$(mktemp -d)"
  WORK_IN="$WORK"
fi
trap 'rm -rf "$WORK"' EXIT
mkdir -p "$WORK/debian"

# Runs a command where the tools are; paths under $WORK are given as
# $WORK_IN/... (the same place, seen from there).
tool() {
  if [ "$USE_ROOT" = 1 ]; then
    PI_ROOT="$PI_ROOT" bash "$REPO/deploy/pi.sh" in-root \
      /usr/bin/env SOURCE_DATE_EPOCH="$SOURCE_DATE_EPOCH" "$@"
  else
    /usr/bin/env "$@"
  fi
}
has_tool() { tool sh -c "command -v $1" >/dev/null 2>&1; }

if [ "$ARCH" = amd64 ]; then
  STRIP_RUN=(/usr/bin/env) # strip on this machine (the binaries were built here)
  STRIP_AT="$WORK"
  command -v strip >/dev/null || die "strip is missing: apt-get install binutils"
elif [ "$USE_ROOT" = 1 ] && has_tool "$STRIP"; then
  STRIP_RUN=(tool)
  STRIP_AT="$WORK_IN"
elif command -v "$STRIP" >/dev/null; then
  STRIP_RUN=(/usr/bin/env)
  STRIP_AT="$WORK"
else
  die "$STRIP is missing: make the build root with \`deploy/pi.sh root\`"
fi
SHLIBDEPS=0
if [ "$USE_ROOT" = 1 ] && has_tool dpkg-shlibdeps; then SHLIBDEPS=1; fi

# --- the packages ------------------------------------------------------------
umask 022
DATE_R="$(date -u -R -d "@$SOURCE_DATE_EPOCH")"
YEAR="$(date -u -d "@$SOURCE_DATE_EPOCH" +%Y)"
FIRST_YEAR="$(git -C "$REPO" log --reverse --format=%cd --date=format:%Y 2>/dev/null | head -n1)" || true
YEARS="${FIRST_YEAR:-$YEAR}"
[ "$YEARS" = "$YEAR" ] || YEARS="$YEARS-$YEAR"
ORIGIN="the deckwatch $VERSION sources, $BIN_DIR"

# Depends of the ELF files of a package (paths relative to its tree).
shlib_depends() { # PKG FILE...
  local pkg=$1
  shift
  if [ "$SHLIBDEPS" = 1 ]; then
    local args=() f out
    printf 'Source: deckwatch\n\nPackage: %s\nArchitecture: %s\n' "$pkg" "$ARCH" >"$WORK/debian/control"
    for f in "$@"; do args+=("-e$WORK_IN/debian/$pkg/$f"); done
    # (The /usr-merge diversions of trixie's libc6 make it warn on every
    # run: not shown.)
    out="$(tool DEB_HOST_ARCH="$ARCH" /usr/bin/env -C "$WORK_IN" \
      dpkg-shlibdeps -O "${args[@]}" 2>"$WORK/shlibdeps.err")" \
      || { cat "$WORK/shlibdeps.err" >&2; die "dpkg-shlibdeps failed for $pkg"; }
    grep -v -e 'diversions involved' -e '^ diversion by' "$WORK/shlibdeps.err" >&2 || true
    sed -n 's/^shlibs:Depends=//p' <<<"$out"
    return
  fi
  # No dpkg-shlibdeps: NEEDED entries mapped to their Debian packages;
  # libc6 at the newest GLIBC_ symbol version used.
  local f lib glibc=0 deps=()
  for f in "$@"; do
    for lib in $(readelf -d "$WORK/debian/$pkg/$f" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p'); do
      case "$lib" in
        libc.so.6 | libm.so.6 | libdl.so.2 | librt.so.1 | libpthread.so.0 | ld-linux-*) deps+=(libc6) ;;
        libgcc_s.so.1) deps+=(libgcc-s1) ;;
        libstdc++.so.6) deps+=(libstdc++6) ;;
        libcamera.so.0.4 | libcamera-base.so.0.4) deps+=(libcamera0.4) ;;
        *) die "$pkg/$f needs $lib: no package known for it; install dpkg-dev in $PI_ROOT (dpkg-shlibdeps)" ;;
      esac
    done
    local v
    v="$(readelf -V --wide "$WORK/debian/$pkg/$f" | grep -o 'GLIBC_[0-9][0-9.]*' | sed 's/GLIBC_//' | sort -V | tail -n1)"
    if [ -n "$v" ] && [ "$(printf '%s\n%s\n' "$glibc" "$v" | sort -V | tail -n1)" = "$v" ]; then glibc=$v; fi
  done
  local out=() p
  for p in $(printf '%s\n' "${deps[@]}" | sort -u); do
    if [ "$p" = libc6 ] && [ "$glibc" != 0 ]; then out+=("libc6 (>= $glibc)"); else out+=("$p"); fi
  done
  local IFS=,
  local joined="${out[*]}"
  say "$pkg: no dpkg-shlibdeps in $PI_ROOT; Depends from readelf NEEDED: ${joined//,/, }"
  printf '%s\n' "${joined//,/, }"
}

# usr/share/doc/PKG: copyright, changelog.gz, README.md (named by the
# unit's Documentation=, so not compressed), and other docs gzip'ed.
write_docs() { # PKG README [FILE NAME]...
  local pkg=$1 readme=$2 doc="$WORK/debian/$1/usr/share/doc/$1"
  shift 2
  install -d "$doc"
  install -m 0644 "$REPO/$readme" "$doc/README.md"
  while [ $# -ge 2 ]; do
    gzip -9nc "$REPO/$1" >"$doc/$2.gz"
    chmod 0644 "$doc/$2.gz"
    shift 2
  done
  {
    printf 'deckwatch (%s) unstable; urgency=medium\n\n' "$VERSION"
    printf '  * Packaged by deploy/deb.sh from the deckwatch %s binaries (%s).\n\n' "$VERSION" "$ARCH"
    printf ' -- %s  %s\n' "$MAINTAINER" "$DATE_R"
  } | gzip -9n >"$doc/changelog.gz"
  chmod 0644 "$doc/changelog.gz"
  write_copyright "$pkg" >"$doc/copyright"
  chmod 0644 "$doc/copyright"
}

write_copyright() { # PKG
  cat <<EOF
Format: https://www.debian.org/doc/packaging-manuals/copyright-format/1.0/
Upstream-Name: deckwatch
Upstream-Contact: $MAINTAINER
Source: $HOMEPAGE
Comment: A binary package built by deploy/deb.sh from $ORIGIN; the Files
 patterns name the installed files. The executables statically include
 the Rust crates of the source's Cargo.lock, each under the licence its
 Cargo.toml states: mostly MIT and/or Apache-2.0; Eclipse Zenoh
 EPL-2.0 OR Apache-2.0; OpenH264 (C, built in) BSD-2-Clause; ring
 Apache-2.0 AND ISC; others BSD-3-Clause, ISC, Zlib, Unlicense OR MIT,
 CC0-1.0, MPL-2.0, CDLA-Permissive-2.0 (webpki-roots) and Unicode-3.0;
 unsafe-libyaml, libyaml translated to Rust, MIT.

Files: *
Copyright: $YEARS deckwatch contributors
License: $LICENSE
EOF
  if [ "$1" = deckwatch-node ]; then
    cat <<EOF

Files: usr/lib/deckwatch/$ORT_NAME
Copyright: Microsoft Corporation
License: Expat
Comment: ONNX Runtime $ORT_VERSION, the library of the PyPI onnxruntime
 $ORT_VERSION wheel (manylinux, x86-64 or aarch64), unmodified. ONNX Runtime is
 under the MIT licence; the third-party components built into it (among
 them libcurl and Mbed TLS) are listed with their licences in the wheel's
 onnxruntime/ThirdPartyNotices.txt (onnxruntime-ThirdPartyNotices.txt.gz
 here, where the build kept it).

Files: usr/share/deckwatch/models/*
Copyright: $YEARS deckwatch contributors
License: AGPL-3.0
Comment: vehicle-det.onnx (YOLOv8n) and tire-seg.onnx (YOLOv8n-seg), trained
 from the YOLOv8 yaml, without pretrained weights, with Ultralytics on the
 project's own simulator images, and their int8 copies (*-int8.onnx); Ultralytics (AGPL-3.0) marks the models it
 exports as AGPL-3.0, so they are treated as AGPL-3.0 artefacts. Data,
 training recipe and checksums: /usr/share/doc/deckwatch-node/models.md.gz.
EOF
  fi
  cat <<EOF

License: Apache-2.0
 Licensed under the Apache License, Version 2.0 (the "License"); you may not
 use this software except in compliance with the License. Unless required by
 applicable law or agreed to in writing, software distributed under the
 License is distributed on an "AS IS" BASIS, WITHOUT WARRANTIES OR
 CONDITIONS OF ANY KIND, either express or implied.
 .
 On Debian systems, the full text of the Apache License, Version 2.0 can be
 found in the file '/usr/share/common-licenses/Apache-2.0'.
EOF
  if [ "$1" = deckwatch-node ]; then
    cat <<'EOF'

License: Expat
 Permission is hereby granted, free of charge, to any person obtaining a copy
 of this software and associated documentation files (the "Software"), to deal
 in the Software without restriction, including without limitation the rights
 to use, copy, modify, merge, publish, distribute, sublicense, and/or sell
 copies of the Software, and to permit persons to whom the Software is
 furnished to do so, subject to the following conditions:
 .
 The above copyright notice and this permission notice shall be included in
 all copies or substantial portions of the Software.
 .
 THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR
 IMPLIED, INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF MERCHANTABILITY,
 FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE
 AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES OR OTHER
 LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR OTHERWISE, ARISING FROM,
 OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER DEALINGS IN THE
 SOFTWARE.

License: AGPL-3.0
 This program is free software: you can redistribute it and/or modify it
 under the terms of the GNU Affero General Public License as published by the
 Free Software Foundation, version 3.
 .
 This program is distributed in the hope that it will be useful, but WITHOUT
 ANY WARRANTY; without even the implied warranty of MERCHANTABILITY or
 FITNESS FOR A PARTICULAR PURPOSE. See the GNU Affero General Public License
 for more details.
 .
 On Debian systems, the full text of the GNU Affero General Public License
 version 3 can be found in the file '/usr/share/common-licenses/AGPL-3.0'.
EOF
  fi
}

# Lintian overrides, each with why (lintian --show-overrides prints them).
write_overrides() { # PKG
  local d="$WORK/debian/$1/usr/share/lintian/overrides"
  install -d "$d"
  {
    printf '# unsafe-libyaml (MIT), libyaml translated to Rust, is linked in statically\n'
    printf '# like every Rust crate (zenoh-config -> serde_yaml -> unsafe-libyaml).\n'
    printf '%s: embedded-library libyaml [usr/bin/%s]\n' "$1" "$1"
    if [ "$1" = deckwatch-node ]; then
      printf '# ONNX Runtime as Microsoft builds it for the PyPI wheel, shipped unmodified,\n'
      printf '# has libcurl and Mbed TLS built in (its ThirdPartyNotices.txt).\n'
      printf '%s: embedded-library curl [usr/lib/deckwatch/%s]\n' "$1" "$ORT_NAME"
      printf '%s: embedded-library mbedtls [usr/lib/deckwatch/%s]\n' "$1" "$ORT_NAME"
    fi
  } >"$d/$1"
  chmod 0644 "$d/$1"
}

# The maintainer scripts; UNITS: what systemd knows the package's units by.
# The user and state directory are shared by both packages.
write_scripts() { # PKG STATE_SUBDIR
  local pkg=$1 sub=$2 d="$WORK/debian/$1/DEBIAN" active restart stop purge_links
  if [ "$pkg" = deckwatch-node ]; then
    # Instances are enabled per camera by the administrator, never here.
    active="systemctl list-units --plain --no-legend --state=active 'deckwatch-node@*.service' | awk '{print \$1}'"
    purge_links="/etc/systemd/system/*.wants/deckwatch-node@*.service"
  else
    active="systemctl list-units --plain --no-legend --state=active deckwatch-aggregator.service | awk '{print \$1}'"
    purge_links="/etc/systemd/system/*.wants/deckwatch-aggregator.service"
  fi
  restart="        # An upgrade restarts what runs (deb-systemd-invoke asks policy-rc.d).
        if [ -n \"\$2\" ] && command -v deb-systemd-invoke >/dev/null 2>&1; then
            units=\$($active) || units=
            if [ -n \"\$units\" ]; then
                # shellcheck disable=SC2086 # one unit per word
                deb-systemd-invoke restart \$units || true
            fi
        fi"
  stop="if [ \"\$1\" = remove ] && [ -d /run/systemd/system ] && command -v deb-systemd-invoke >/dev/null 2>&1; then
    units=\$($active) || units=
    if [ -n \"\$units\" ]; then
        # shellcheck disable=SC2086 # one unit per word
        deb-systemd-invoke stop \$units || true
    fi
fi"

  cat >"$d/postinst" <<EOF
#!/bin/sh
set -e

if [ "\$1" = configure ]; then
    # The system user of the deckwatch services (no login, no home of its own
    # beyond the state directory).
    if ! getent group deckwatch >/dev/null; then
        groupadd --system deckwatch
    fi
    if ! getent passwd deckwatch >/dev/null; then
        useradd --system --gid deckwatch --home-dir /var/lib/deckwatch \\
            --no-create-home --shell /usr/sbin/nologin \\
            --comment "deckwatch services" deckwatch
    fi
    if [ ! -d /var/lib/deckwatch ]; then
        install -d -o deckwatch -g deckwatch -m 0750 /var/lib/deckwatch
    fi
    # The certificates (SECURITY.md.gz in /usr/share/doc/$pkg):
    # readable by root only; systemd hands them over with LoadCredential=.
    if [ ! -d /etc/deckwatch/pki ]; then
        install -d -m 0700 /etc/deckwatch/pki
    fi
fi

if [ "\$1" = configure ] || [ "\$1" = abort-upgrade ] || [ "\$1" = abort-deconfigure ] || [ "\$1" = abort-remove ]; then
    if [ -d /run/systemd/system ] && command -v systemctl >/dev/null 2>&1; then
        systemctl --system daemon-reload >/dev/null || true
$restart
    fi
fi

exit 0
EOF

  cat >"$d/prerm" <<EOF
#!/bin/sh
set -e

$stop

exit 0
EOF

  cat >"$d/postrm" <<EOF
#!/bin/sh
set -e

if [ "\$1" = remove ] || [ "\$1" = purge ]; then
    if [ -d /run/systemd/system ] && command -v systemctl >/dev/null 2>&1; then
        systemctl --system daemon-reload >/dev/null || true
    fi
fi

if [ "\$1" = purge ]; then
    # Links left by \`systemctl enable\` (the unit file is gone).
    for link in $purge_links; do
        if [ -L "\$link" ]; then
            rm -f "\$link"
        fi
    done
$sub
    # Shared with the other deckwatch package; removed once empty. The
    # deckwatch user stays (files may still belong to it).
    rmdir /var/lib/deckwatch 2>/dev/null || true
    rmdir /etc/deckwatch/pki 2>/dev/null || true
    rmdir /etc/deckwatch 2>/dev/null || true
fi

exit 0
EOF
  chmod 0755 "$d/postinst" "$d/prerm" "$d/postrm"
}

# PKG SYNOPSIS EXTENDED CONFFILE... : control, conffiles, md5sums, .deb.
finish() {
  local pkg=$1 synopsis=$2 extended=$3 depends=$4 recommends=$5 tree="$WORK/debian/$1"
  shift 5
  printf '%s\n' "$@" >"$tree/DEBIAN/conffiles"
  (cd "$tree" && find . -type f ! -path './DEBIAN/*' -printf '%P\0' | LC_ALL=C sort -z \
    | xargs -0 md5sum) >"$tree/DEBIAN/md5sums"
  local size
  size="$(du -sk --apparent-size --exclude=DEBIAN "$tree" | cut -f1)"
  {
    printf 'Package: %s\n' "$pkg"
    printf 'Source: deckwatch\n'
    printf 'Version: %s\n' "$VERSION"
    printf 'Architecture: %s\n' "$ARCH"
    printf 'Maintainer: %s\n' "$MAINTAINER"
    printf 'Installed-Size: %s\n' "$size"
    printf 'Depends: %s\n' "$depends"
    [ -z "$recommends" ] || printf 'Recommends: %s\n' "$recommends"
    printf 'Section: misc\n'
    printf 'Priority: optional\n'
    printf 'Description: %s\n' "$synopsis"
    printf '%s\n' "$extended"
  } >"$tree/DEBIAN/control"
  chmod 0644 "$tree/DEBIAN/control" "$tree/DEBIAN/conffiles" "$tree/DEBIAN/md5sums"
  find "$tree" -exec touch -h -d "@$SOURCE_DATE_EPOCH" {} +
  local deb="${pkg}_${VERSION}_${ARCH}.deb"
  tool dpkg-deb --root-owner-group -Zxz --build "$WORK_IN/debian/$pkg" "$WORK_IN/$deb" >/dev/null \
    || die "dpkg-deb --build $pkg failed"
  mkdir -p "$OUTDIR"
  cp "$WORK/$deb" "$OUTDIR/$deb.tmp"
  mv -f "$OUTDIR/$deb.tmp" "$OUTDIR/$deb"
  say "$OUTDIR/$deb ($(du -h "$OUTDIR/$deb" | cut -f1); Depends: $depends)"
}

# The stripped executable of PKG at usr/bin/NAME.
install_bin() { # PKG NAME
  install -d "$WORK/debian/$1/usr/bin"
  install -m 0755 "$REPO/$BIN_DIR/$2" "$WORK/debian/$1/usr/bin/$2"
  "${STRIP_RUN[@]}" "$STRIP" --remove-section=.comment --remove-section=.note \
    "$STRIP_AT/debian/$1/usr/bin/$2" || die "$STRIP failed on $BIN_DIR/$2"
}

ABOUT=" deckwatch turns traffic cameras on a bridge shoulder into the time history
 of where every vehicle tire touches the deck, in the bridge's finite-element
 coordinates: the moving-load input of a bridge digital twin (model updating,
 damage detection), weigh-in-motion and load rating. Camera nodes publish
 tire contact points over Zenoh with mutual TLS; one aggregator per bridge
 merges them.
 ."

# deckwatch-node
P=deckwatch-node
install -d "$WORK/debian/$P/DEBIAN" "$WORK/debian/$P/etc/deckwatch" "$WORK/debian/$P/usr/lib/systemd/system" \
  "$WORK/debian/$P/usr/lib/deckwatch" "$WORK/debian/$P/usr/share/deckwatch/models"
install_bin "$P" deckwatch-node
install -m 0644 "$REPO/systemd/deckwatch-node@.service" "$WORK/debian/$P/usr/lib/systemd/system/"
install -m 0644 "$REPO/deploy/node.toml" "$WORK/debian/$P/etc/deckwatch/node.toml"
install -m 0644 "$REPO/$ORT" "$WORK/debian/$P/usr/lib/deckwatch/$ORT_NAME"
install -m 0644 "$REPO/models/vehicle-det.onnx" "$REPO/models/tire-seg.onnx" \
  "$REPO/models/vehicle-det-int8.onnx" "$REPO/models/tire-seg-int8.onnx" \
  "$WORK/debian/$P/usr/share/deckwatch/models/"
write_docs "$P" node/README.md models/README.md models.md deploy/SECURITY.md SECURITY.md
# ONNX Runtime's notices, where they were kept beside the library (the
# wheel's onnxruntime/ThirdPartyNotices.txt).
ORT_NOTICES="$(dirname "$ORT")/ThirdPartyNotices.txt"
if [ -f "$REPO/$ORT_NOTICES" ]; then
  gzip -9nc "$REPO/$ORT_NOTICES" >"$WORK/debian/$P/usr/share/doc/$P/onnxruntime-ThirdPartyNotices.txt.gz"
  chmod 0644 "$WORK/debian/$P/usr/share/doc/$P/onnxruntime-ThirdPartyNotices.txt.gz"
else
  say "note: no $ORT_NOTICES (ONNX Runtime's third-party notices) to ship"
fi
write_overrides "$P"
write_scripts "$P" "    rm -rf /var/lib/deckwatch/spool"
DEPENDS="$(shlib_depends "$P" usr/bin/deckwatch-node "usr/lib/deckwatch/$ORT_NAME"), passwd"
finish "$P" \
  "bridge traffic camera node: tire contact points from video" \
  "$ABOUT
 This package holds the camera node, one per camera (a Raspberry Pi 4 or 5
 with a Camera Module 3 or a USB camera): it stamps every frame with GPS
 time from gpsd, tracks the deck's landmarks to re-solve the image-to-deck
 homography each frame, detects and tracks the vehicles and segments their
 tires with two ONNX models (included, with the ONNX Runtime library that
 runs them), maps each tire's contact point onto the deck with its
 uncertainty and publishes it to the aggregator. Unacknowledged messages
 are spooled on disk. It can also record and replay camera streams.
 .
 One systemd instance runs per camera: copy /etc/deckwatch/node.toml to
 /etc/deckwatch/node-CAMERA.toml, add the camera config and the camera's
 certificates in /etc/deckwatch/pki, then enable deckwatch-node@CAMERA." \
  "$DEPENDS" \
  "gpsd" \
  /etc/deckwatch/node.toml

# deckwatch-aggregator
P=deckwatch-aggregator
install -d "$WORK/debian/$P/DEBIAN" "$WORK/debian/$P/etc/deckwatch" "$WORK/debian/$P/usr/lib/systemd/system"
install_bin "$P" deckwatch-aggregator
install -m 0644 "$REPO/systemd/deckwatch-aggregator.service" "$WORK/debian/$P/usr/lib/systemd/system/"
install -m 0644 "$REPO/deploy/aggregator.toml" "$WORK/debian/$P/etc/deckwatch/aggregator.toml"
write_docs "$P" aggregator/README.md deploy/SECURITY.md SECURITY.md
write_overrides "$P"
write_scripts "$P" "    # The fused outputs (aggregator.out, /var/lib/deckwatch/fused by default)
    # are measurements: kept."
DEPENDS="$(shlib_depends "$P" usr/bin/deckwatch-aggregator), passwd"
finish "$P" \
  "bridge traffic camera aggregator: fused tire tracks" \
  "$ABOUT
 This package holds the aggregator, one per bridge: it subscribes to the
 camera nodes over Zenoh (mutual TLS, access control by certificate name),
 aligns their messages in GPS time with per-camera watermarks, binds the
 cameras' tracks into vehicles and tire slots, fuses and smooths each
 passage, and writes the fused tire points as CSV and Parquet (and the
 12-column table of tri-axle trucks) while publishing them over Zenoh. A
 journal on disk makes a restart lose nothing. It also issues the bridge's
 certificates (deckwatch-aggregator certs) and scores an output against
 ground truth.
 .
 Configure /etc/deckwatch/aggregator.toml and the certificates in
 /etc/deckwatch/pki, then enable deckwatch-aggregator." \
  "$DEPENDS" \
  "" \
  /etc/deckwatch/aggregator.toml

#!/usr/bin/env bash
# Unpack (not install) a Debian package into a cached folder, once, and print
# the folder on the last line of stdout: its tools run from there without
# the package's maintainer scripts (no daemon started, no user added).
#
#   scripts/unpack-deb.sh PACKAGE   ->  ${PLPP_CACHE:-~/.cache/plpp}/deb/PACKAGE
#
# `apt-get download` fetches the .deb (kept in the folder beside what it
# unpacked); as root it runs `apt-get update` when the download fails for
# want of package lists. Exits 1, saying why, when the package cannot be had.
set -euo pipefail
PKG=${1:?usage: scripts/unpack-deb.sh PACKAGE}
CACHE=${PLPP_CACHE:-$HOME/.cache/plpp}
DEST=$CACHE/deb/$PKG
if [ -f "$DEST/.unpacked" ]; then
    echo "$DEST"
    exit 0
fi
command -v apt-get >/dev/null && command -v dpkg-deb >/dev/null \
    || { echo "unpack-deb: no apt-get/dpkg-deb here (not Debian): cannot get $PKG" >&2; exit 1; }
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
echo "unpack-deb: fetching Debian's $PKG into $DEST (once)" >&2
if ! (cd "$TMP" && apt-get download "$PKG") >"$TMP/apt.log" 2>&1; then
    if [ "$(id -u)" = 0 ]; then
        apt-get update -q >>"$TMP/apt.log" 2>&1 || true
        (cd "$TMP" && apt-get download "$PKG") >>"$TMP/apt.log" 2>&1 \
            || { tail -3 "$TMP/apt.log" >&2; echo "unpack-deb: apt-get download $PKG failed" >&2; exit 1; }
    else
        tail -3 "$TMP/apt.log" >&2
        echo "unpack-deb: apt-get download $PKG failed (not root: no apt-get update tried)" >&2
        exit 1
    fi
fi
rm -rf "$DEST"
mkdir -p "$DEST"
deb=$(ls "$TMP"/"$PKG"_*.deb)
dpkg-deb -x "$deb" "$DEST"
cp "$deb" "$DEST/"
touch "$DEST/.unpacked"
echo "$DEST"

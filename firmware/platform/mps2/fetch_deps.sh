#!/bin/sh
# Unpack Debian bookworm's nanopb 0.4.7 and mbedtls 2.28.3 source packages
# into DIR/nanopb and DIR/mbedtls for the MCU build (platform/mps2/deps.cmake).
# apt-get verifies the downloads against the signed source index; a temporary
# deb-src list and index under DIR leave the machine's apt configuration alone.
set -eu
dir=$1
mkdir -p "$dir/apt/lists/partial"
cd "$dir"
printf 'deb-src http://deb.debian.org/debian bookworm main\n' > apt/sources.list
apt="-o Dir::Etc::SourceList=$PWD/apt/sources.list -o Dir::Etc::SourceParts=/dev/null
     -o Dir::State::Lists=$PWD/apt/lists"
# shellcheck disable=SC2086
apt-get -qq $apt update
# shellcheck disable=SC2086
apt-get -qq $apt source --download-only nanopb=0.4.7-2 mbedtls=2.28.3-1
# Neither package carries Debian patches, so the upstream tarballs are the sources.
rm -rf nanopb mbedtls
mkdir nanopb mbedtls
tar -xzf nanopb_0.4.7.orig.tar.gz -C nanopb --strip-components=1
tar -xzf mbedtls_2.28.3.orig.tar.gz -C mbedtls --strip-components=1

#!/usr/bin/env bash
# Build SUNDIALS at -O3 into PREFIX (default .deps/sundials): the source of
# Debian's own package, the version libsundials-dev has, with Debian's
# patches, fetched from Debian's archive with apt (signatures checked).
#
# Why: Debian 12 builds its SUNDIALS without optimisation (debian/rules sets
# CMAKE_C_FLAGS=-fcommon, which replaces dpkg-buildflags' -O2, and no build
# type), and CVODE/ARKODE's vector and dense-matrix loops are most of a
# simulator's time: the He 2001 muscle's ramp_hold took 108.5M
# instructions with Debian's libraries and 64.5M with these at -O2, the same
# output to the bit; -O3, which vectorises the dense LU's and the vectors'
# loops, takes another 8 % (stance 15 %), again to the bit. Only what nm
# links is built (CVODE, ARKODE, KINSOL, serial vectors, dense and sparse
# matrices, KLU), static and position-independent, so that simulators and
# nmc build --shared libraries take it alike.
#
# Usage: tools/build_sundials.sh [PREFIX]; does nothing when PREFIX already
# holds this build (its stamp names the version and the flags).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
prefix=${1:-"$repo/.deps/sundials"}
version=$(dpkg-query -W -f='${Version}' libsundials-dev)
flags="-O3 -fcommon"
stamp="$prefix/.nm-sundials"
want="sundials $version, CFLAGS $flags, static PIC: cvode arkode kinsol klu; cvode_impl.h"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
echo "setup: building SUNDIALS $version ($flags) into $prefix (Debian's is unoptimised)"

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# Each step's output goes to a log, shown only when the step fails.
quiet() { "$@" >>"$work/log" 2>&1 || { cat "$work/log" >&2; echo "setup: SUNDIALS build failed" >&2; exit 1; }; }
# A private apt configuration with a deb-src entry for this machine's
# Debian release (the system's sources stay as they are): the mirror the
# system's own debian.sources or sources.list names first, then
# deb.debian.org.
codename=$(. /etc/os-release && echo "$VERSION_CODENAME")
mirrors=$( (grep -hs -m1 '^URIs:' /etc/apt/sources.list.d/debian.sources | awk '{print $2}';
            grep -hs -m1 -E '^deb +(http|https)://' /etc/apt/sources.list | awk '{print $2}';
            echo http://deb.debian.org/debian) | awk '!seen[$0]++')
apt_opts=(-o Dir::Etc::sourcelist=/dev/null -o Dir::Etc::sourceparts="$work/apt"
          -o Dir::State::Lists="$work/apt/lists" -o APT::Sandbox::User=root)
fetched=0
for mirror in $mirrors; do
  rm -rf "$work/apt" "$work/src"
  mkdir -p "$work/apt/lists/partial" "$work/src"
  printf 'Types: deb-src\nURIs: %s\nSuites: %s\nComponents: main\nSigned-By: %s\n' "$mirror" \
         "$codename" /usr/share/keyrings/debian-archive-keyring.gpg > "$work/apt/src.sources"
  if apt-get "${apt_opts[@]}" update >>"$work/log" 2>&1 &&
     (cd "$work/src" && apt-get "${apt_opts[@]}" source --download-only "sundials=$version") \
       >>"$work/log" 2>&1; then
    fetched=1
    break
  fi
done
if [ "$fetched" != 1 ]; then
  cat "$work/log" >&2
  echo "setup: cannot fetch Debian's source of sundials $version (tried: $mirrors)" >&2
  exit 1
fi
# apt has checked the files against the archive's signed index; the .dsc's
# own signature needs the uploader's key, which Debian does not install.
quiet dpkg-source --no-check -x "$work"/src/sundials_*.dsc "$work/sundials"

quiet cmake -S "$work/sundials" -B "$work/build" -DCMAKE_BUILD_TYPE=None -DCMAKE_C_FLAGS="$flags" \
      -DCMAKE_INSTALL_PREFIX="$prefix" -DCMAKE_INSTALL_LIBDIR=lib \
      -DCMAKE_POSITION_INDEPENDENT_CODE=ON -DBUILD_SHARED_LIBS=OFF -DBUILD_STATIC_LIBS=ON \
      -DBUILD_CVODE=ON -DBUILD_ARKODE=ON -DBUILD_KINSOL=ON \
      -DBUILD_CVODES=OFF -DBUILD_IDA=OFF -DBUILD_IDAS=OFF -DBUILD_FORTRAN_MODULE_INTERFACE=OFF \
      -DEXAMPLES_ENABLE_C=OFF -DEXAMPLES_ENABLE_CXX=OFF -DEXAMPLES_INSTALL=OFF \
      -DENABLE_KLU=ON -DKLU_INCLUDE_DIR=/usr/include/suitesparse \
      -DKLU_LIBRARY_DIR=/usr/lib/"$(dpkg-architecture -qDEB_HOST_MULTIARCH)"
quiet cmake --build "$work/build" -j "$(nproc)"
rm -rf "$prefix"
quiet cmake --install "$work/build"
# CVODE's private header and those it includes, for the one runtime file
# that reads its Nordsieck array (runtime/src/cvode_nordsieck.c): from the
# source these libraries were built from, so the layout is theirs.
mkdir -p "$prefix/include/nm-private"
cp "$work"/sundials/src/cvode/{cvode_impl.h,cvode_proj_impl.h} \
   "$work"/sundials/src/sundials/{sundials_context_impl.h,sundials_logger_impl.h,sundials_hashmap.h} \
   "$prefix/include/nm-private/"
echo "$want" > "$stamp"

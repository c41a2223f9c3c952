#!/usr/bin/env bash
# Idempotent set-up for a fresh Debian 12 machine, run as root: the Debian
# packages nm builds against, and a virtual environment .venv/ with the
# Python packages of compiler/requirements.txt and the compiler itself
# (editable, so `.venv/bin/nmc` runs this checkout). Running it again only
# checks that everything is there.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)

# dpkg-dev, xz-utils and debian-archive-keyring: dpkg-source, to unpack
# Debian's SUNDIALS source, and the keys apt checks its index with
# (tools/build_sundials.sh); iproute2: `ip`, which the live test needs
# inside its network namespace;
# openjdk-17-jdk-headless: javac and java, with which a test decodes the
# per-model LCM frames as lcm-spy (Java) would;
# libopenblas0-pthread: Debian's optimised BLAS and LAPACK, which LAPACKE
# then calls (Debian's alternatives rank it above the reference build that
# liblapacke-dev brings): the stance model's MRE evaluations (dgeev at
# N = 69) ran 1,145-1,197/s with the reference build, 1,535-1,589/s with it.
debs=(build-essential cmake pkg-config python3 python3-venv python3-pip
      libsundials-dev libsuitesparse-dev libnlopt-dev liblapacke-dev libopenblas0-pthread libcmocka-dev
      liblcm-dev liblcm-bin libglib2.0-dev libjansson-dev libgsl-dev libdouble-conversion-dev
      dpkg-dev xz-utils debian-archive-keyring iproute2 openjdk-17-jdk-headless)
missing=()
for p in "${debs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

# SUNDIALS at -O3 from Debian's source (Debian's binaries are unoptimised).
bash "$repo/tools/build_sundials.sh"

venv="$repo/.venv"
if [ ! -x "$venv/bin/python" ]; then
  echo "setup: creating $venv"
  python3 -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip install -q --disable-pip-version-check)
stamp="$venv/.nm-requirements"
if ! cmp -s "$repo/compiler/requirements.txt" "$stamp" 2>/dev/null; then
  "${pip[@]}" -r "$repo/compiler/requirements.txt"
  "${pip[@]}" --no-deps -e "$repo/compiler"
  cp "$repo/compiler/requirements.txt" "$stamp"
fi

#!/usr/bin/env bash
# Idempotent set-up for a fresh Debian 12 machine (run as root): the Debian
# packages nm builds against, the Python packages the compiler and tools use,
# and the compiler itself (editable). Safe to run again; does nothing new then.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)

debs=(build-essential cmake pkg-config
      libsundials-dev libnlopt-dev liblapacke-dev libcmocka-dev
      liblcm-dev liblcm-bin libglib2.0-dev)
missing=()
for p in "${debs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

py=${PYTHON:-python3}
"$py" -m pip install -q --disable-pip-version-check -r "$here/compiler/requirements.txt"
"$py" -m pip install -q --disable-pip-version-check --no-deps -e "$here/compiler"

#!/usr/bin/env bash
# Delays benchmark, nm vs JiTCDDE: installs tools/bench/requirements.txt into
# .venv, builds the project if it has not been built, runs
# tools/bench/delays.py and rewrites the delay section of docs/benchmarks.md.
# Arguments go to delays.py (--repeats N, --rtols ..., --models ...,
# --nm-src DIR); with --quick it is a smoke run that leaves the docs alone.
# The build directory is $NM_BUILD_DIR, else build/.
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
cd "$repo"
py="$repo/.venv/bin/python"
[ -x "$py" ] || bash tools/setup.sh
"$py" -m pip install -q --disable-pip-version-check -r tools/bench/requirements.txt
build="${NM_BUILD_DIR:-$repo/build}"
if [ ! -f "$build/nmrt-link.txt" ]; then
  cmake -S . -B "$build" -DPython3_EXECUTABLE="$py" >/dev/null
  cmake --build "$build" -j "$(nproc)"
fi
export NM_BUILD_DIR="$build"
docs=(--docs docs/benchmarks.md)
for a in "$@"; do
  [ "$a" = "--quick" ] && docs=()
done
"$py" tools/bench/delays.py "${docs[@]}" "$@"

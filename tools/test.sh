#!/usr/bin/env bash
# Every test: set-up, then one build with ctest (cmocka runtime tests, the
# compiler's pytest suites, end-to-end model runs), then the runtime tests
# and a few generated models again in a second configuration under
# AddressSanitizer and UBSan.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
cd "$repo"
bash tools/setup.sh
py="$repo/.venv/bin/python"
jobs=$(nproc)

cmake -S . -B build -DPython3_EXECUTABLE="$py" >/dev/null
cmake --build build -j "$jobs"
ctest --test-dir build --output-on-failure -j "$jobs"

cmake -S . -B build-asan -DNM_SANITIZE=ON -DNM_BUILD_MODELS=OFF -DCMAKE_BUILD_TYPE=Debug \
      -DPython3_EXECUTABLE="$py" >/dev/null
cmake --build build-asan -j "$jobs"
ctest --test-dir build-asan --output-on-failure -L runtime

#!/usr/bin/env bash
# The main job: set-up, build every model, and run the demo reproduction.
# Until the He et al. 2001 model lands this is the pendulum_reflex example:
# its push_recovery experiment as CSV and a PNG figure in out/.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
cd "$repo"
bash tools/setup.sh
py="$repo/.venv/bin/python"
cmake -S . -B build -DPython3_EXECUTABLE="$py" >/dev/null
cmake --build build -j "$(nproc)"
mkdir -p out
build/models/pendulum_reflex --experiment push_recovery --out out/pendulum_reflex.csv
"$py" tools/nm-plot out/pendulum_reflex.csv --png out/pendulum_reflex.png \
      --title "pendulum_reflex: push_recovery"
echo "wrote out/pendulum_reflex.csv and out/pendulum_reflex.png"

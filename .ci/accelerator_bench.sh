#!/usr/bin/env bash
# Benchmarks on an accelerator machine (GPU), written to run unattended, e.g. through the device tool:
#   bash .ci/accelerator_bench.sh OUT_DIR
# Needs a jax with the accelerator's plugin (pip install "jax[cuda12]"); falls back to the CPU build if
# none installs (then says so). Writes OUT_DIR/{env,bench,bench_grid}.json and the logs (bench_train.log).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-${OUT:-accelerator_bench}}"
mkdir -p "$OUT"
python3 -m venv .accel-venv
. .accel-venv/bin/activate
python -m pip install --quiet --upgrade pip
python -m pip install --quiet -e . || exit 1
python -m pip install --quiet "jax[cuda12]" || echo "no CUDA jax wheel installed: running on the CPU build" | tee "$OUT/NOTE"
python - <<'PY' | tee "$OUT/env.json"
import json, jax
print(json.dumps({"jax": jax.__version__, "backend": jax.default_backend(), "devices": [str(d) for d in jax.devices()]}))
PY
# The rollout at 1e5 and 1e6 episodes (median of 3) against the numpy reference, on the default backend.
rals-jax bench --sizes 100000 1000000 --repeats 3 --json "$OUT/bench.json" 2>&1 | tee "$OUT/bench.log"
# The paper's figure slices and the full 11 520-cell grid through the grid engine (trains its models first).
rals-jax bench --grid --full --json "$OUT/bench_grid.json" 2>&1 | tee "$OUT/bench_grid.log"
# 100 vmapped trainings against sequential ones.
python -m rals_jax.bench.training --n 100 --sequential 5 2>&1 | tee "$OUT/bench_train.log"

#!/usr/bin/env bash
# The full-mode quality, robustness and scale benches on a 2-core machine, two processes at a
# time for the quality shards (one thread each), then one at a time, then docs/benchmarks.md. `python -m bench all` runs the same benches
# one after another; this only splits the quality bench in two shards (its row cache makes the
# split and any interrupted run resumable: rerun this script and finished rows are reused).
#   scripts/full_benches.sh            # ~2 h on the 2-core CI machine
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
mkdir -p logs
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
$PY -m bench.quality --shard 0/2 > logs/quality_shard0.log 2>&1 &
q0=$!
$PY -m bench.quality --shard 1/2 > logs/quality_shard1.log 2>&1 &
q1=$!
wait $q0 $q1
$PY -m bench quality --no-report > logs/quality_publish.log 2>&1   # every row cached: publishes
# robustness and scale one at a time on both cores (scale times threads 1 vs 2 itself)
export OMP_NUM_THREADS=2 MKL_NUM_THREADS=2
$PY -m bench robustness --no-report > logs/robustness.log 2>&1
unset OMP_NUM_THREADS MKL_NUM_THREADS
$PY -m bench scale --no-report > logs/scale.log 2>&1
$PY -m bench report

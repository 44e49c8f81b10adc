#!/usr/bin/env bash
# The lines-of-sight measurements behind docs/benchmarks.md and ADR 0003, two processes (one thread
# each), resumable through the row caches:
#   carve:     bench.sight_lines, the carved share of the true solid and the speed
#              -> bench/results/sight_lines.json
#   synthetic: implicit-hoppe with and without lines of sight, Poisson and poisson-hull, every
#              fourth input of the test split (20 inputs covering the 16 parts and 5 presets)
#              -> bench/results/quality_sight.json
#   real:      the same methods on every second input of the real-mesh set with scanner poses
#              (40 of 16 meshes x 5 presets) -> bench/results/real_meshes_sight.json
# EVERY_SYNTHETIC=1 EVERY_REAL=1 measure every input (about three times as long).
#   DATA_ROOT=/path/to/shared/data scripts/sight_benches.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
DATA_ROOT=${DATA_ROOT:-../shared/data}
mkdir -p logs
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
EVERY_SYNTHETIC=${EVERY_SYNTHETIC:-4}
EVERY_REAL=${EVERY_REAL:-2}
METHODS=(--methods implicit-hoppe,poisson,poisson-hull --sight-lines auto,off --sight-methods implicit-hoppe)
( $PY -m bench.sight_lines --data-root "$DATA_ROOT" > logs/sight_carve.log 2>&1
  $PY -m bench.quality "${METHODS[@]}" --every "$EVERY_SYNTHETIC" --no-samples --refine auto \
      --out bench/results/quality_sight.json --figures logs/figures > logs/sight_synthetic.log 2>&1 ) &
$PY -m bench.real_meshes "${METHODS[@]}" --poses with --every "$EVERY_REAL" --data-root "$DATA_ROOT" \
    --out bench/results/real_meshes_sight.json --figures logs/figures > logs/sight_real.log 2>&1 &
wait

#!/usr/bin/env bash
# The lines-of-sight measurements behind docs/benchmarks.md (issue 21), two processes (one thread
# each), resumable through the row caches:
#   carve:     bench.sight_lines, the carved share of the true solid and the speed
#              -> bench/results/sight_lines.json
#   synthetic: implicit-hoppe with and without lines of sight, Poisson and poisson-hull, every
#              second input of the test split (40: 16 parts x 5 presets) -> bench/results/quality_sight.json
#   real:      the same methods on the real-mesh set with scanner poses (16 meshes x 5 presets)
#              -> bench/results/real_meshes_sight.json
#   DATA_ROOT=/path/to/shared/data scripts/sight_benches.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
DATA_ROOT=${DATA_ROOT:-../shared/data}
mkdir -p logs
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
METHODS=(--methods implicit-hoppe,poisson,poisson-hull --sight-lines auto,off --sight-methods implicit-hoppe)
( $PY -m bench.sight_lines --data-root "$DATA_ROOT" > logs/sight_carve.log 2>&1
  $PY -m bench.quality "${METHODS[@]}" --every 2 --no-samples --refine auto \
      --out bench/results/quality_sight.json --figures logs/figures > logs/sight_synthetic.log 2>&1 ) &
$PY -m bench.real_meshes "${METHODS[@]}" --poses with --data-root "$DATA_ROOT" \
    --out bench/results/real_meshes_sight.json --figures logs/figures > logs/sight_real.log 2>&1 &
wait

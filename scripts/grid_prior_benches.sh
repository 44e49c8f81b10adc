#!/usr/bin/env bash
# The two runs behind docs/adr/0004 (grid-prior against the default), two processes (one thread
# each), resumable through the row caches (rerun after an interruption: finished rows are reused):
#   real:      80 of the 160 real-mesh inputs (--every 2) -> bench/results/real_meshes_grid.json
#   synthetic: 16 test parts x 5 presets, no samples       -> bench/results/quality_grid.json
# Methods: grid-prior, implicit-hoppe, poisson, poisson-hull; 128^3, the product's defaults.
#   DATA_ROOT=/path/to/shared/data scripts/grid_prior_benches.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
DATA_ROOT=${DATA_ROOT:-../shared/data}
mkdir -p logs
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
METHODS=grid-prior,implicit-hoppe,poisson,poisson-hull
REAL=(--methods $METHODS --every 2 --data-root "$DATA_ROOT"
      --out bench/results/real_meshes_grid.json --figures logs/figures)
SYNTH=(--methods $METHODS --no-samples --out bench/results/quality_grid.json --figures logs/figures)
for i in 0 1; do
  ( $PY -m bench.real_meshes "${REAL[@]}" --shard $i/2
    $PY -m bench.quality "${SYNTH[@]}" --shard $i/2 ) > logs/grid_shard$i.log 2>&1 &
done
wait
# every row is cached now: these only publish
$PY -m bench.real_meshes "${REAL[@]}" > logs/grid_publish_real.log 2>&1
$PY -m bench.quality "${SYNTH[@]}" > logs/grid_publish_synth.log 2>&1

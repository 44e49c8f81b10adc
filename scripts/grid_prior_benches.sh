#!/usr/bin/env bash
# The two runs behind docs/adr/0004 (grid-prior against the default), two processes (one thread
# each), resumable through the row caches (rerun after an interruption: finished rows are reused):
#   real:      40 of the 160 real-mesh inputs (--every 4) -> bench/results/real_meshes_grid.json
#   synthetic: 40 of 16 test parts x 5 presets (--every 2) -> bench/results/quality_grid.json
# Methods: grid-prior, implicit-hoppe, poisson, poisson-hull; 128^3, the product's defaults.
#   DATA_ROOT=/path/to/shared/data scripts/grid_prior_benches.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
DATA_ROOT=${DATA_ROOT:-../shared/data}
mkdir -p logs
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
METHODS=grid-prior,implicit-hoppe,poisson,poisson-hull
REAL=(--methods $METHODS --every 4 --data-root "$DATA_ROOT"
      --out bench/results/real_meshes_grid.json --figures logs/figures)
SYNTH=(--methods $METHODS --no-samples --every 2 --out bench/results/quality_grid.json --figures logs/figures)
for i in 0 1; do
  ( $PY -m bench.real_meshes "${REAL[@]}" --shard $i/2
    $PY -m bench.quality "${SYNTH[@]}" --shard $i/2 ) > logs/grid_shard$i.log 2>&1 &
done
wait
# every row is cached now: these only publish
$PY -m bench.real_meshes "${REAL[@]}" > logs/grid_publish_real.log 2>&1
$PY -m bench.quality "${SYNTH[@]}" > logs/grid_publish_synth.log 2>&1
# the real-mesh list alternates with / without poses, so --every 4 keeps only inputs with poses:
# every fourth input without poses, measured and published on its own
NOPOSES=(--methods $METHODS --every 4 --poses without --data-root "$DATA_ROOT"
         --out bench/results/real_meshes_grid_noposes.json --figures logs/figures)
for i in 0 1; do
  $PY -m bench.real_meshes "${NOPOSES[@]}" --shard $i/2 > logs/grid_noposes_shard$i.log 2>&1 &
done
wait
$PY -m bench.real_meshes "${NOPOSES[@]}" > logs/grid_publish_noposes.log 2>&1

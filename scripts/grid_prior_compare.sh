#!/usr/bin/env bash
# grid-prior with the weights now in models/weights on the three sets of ADR 0004, grid-prior
# alone (the baselines' rows are in the ADR 0004 results): 40 real-mesh inputs with poses
# (--every 4), 20 without, 40 synthetic test inputs (--every 2). Two processes (one thread each),
# resumable through the row caches (keyed by models/, weights included). TAG names the outputs:
#   TAG=candidate DATA_ROOT=../shared/data scripts/grid_prior_compare.sh
#   -> bench/results/{real_meshes,real_meshes_noposes,quality}_grid_$TAG.json
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
DATA_ROOT=${DATA_ROOT:-../shared/data}
TAG=${TAG:?name the weights being measured}
mkdir -p logs
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
REAL=(--methods grid-prior --every 4 --data-root "$DATA_ROOT"
      --out "bench/results/real_meshes_grid_$TAG.json" --figures logs/figures)
NOPOSES=(--methods grid-prior --every 4 --poses without --data-root "$DATA_ROOT"
         --out "bench/results/real_meshes_noposes_grid_$TAG.json" --figures logs/figures)
SYNTH=(--methods grid-prior --no-samples --every 2 --out "bench/results/quality_grid_$TAG.json" --figures logs/figures)
for i in 0 1; do
  ( $PY -m bench.real_meshes "${REAL[@]}" --shard $i/2
    $PY -m bench.real_meshes "${NOPOSES[@]}" --shard $i/2
    $PY -m bench.quality "${SYNTH[@]}" --shard $i/2 ) > "logs/compare_${TAG}_shard$i.log" 2>&1 &
done
wait
# every row is cached now: these only publish
$PY -m bench.real_meshes "${REAL[@]}" > "logs/compare_${TAG}_real.log" 2>&1
$PY -m bench.real_meshes "${NOPOSES[@]}" > "logs/compare_${TAG}_noposes.log" 2>&1
$PY -m bench.quality "${SYNTH[@]}" > "logs/compare_${TAG}_synth.log" 2>&1

#!/usr/bin/env bash
# The default method with and without the scanners' lines of sight (issue: lines of sight, "each
# field method with and without the constraint, same run"), two processes (one thread each),
# resumable through the row caches:
#   real: grid-prior (sight lines auto / off) beside Poisson and poisson-hull on 40 of the
#         real-mesh inputs with scanner poses (--every 4) -> bench/results/real_meshes_grid_sight.json
#   DATA_ROOT=/path/to/shared/data scripts/grid_sight_benches.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
DATA_ROOT=${DATA_ROOT:-../shared/data}
mkdir -p logs
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
REAL=(--methods grid-prior,poisson,poisson-hull --sight-lines auto,off --sight-methods grid-prior
      --every 4 --data-root "$DATA_ROOT"
      --out bench/results/real_meshes_grid_sight.json --figures logs/figures)
for i in 0 1; do
  $PY -m bench.real_meshes "${REAL[@]}" --shard $i/2 > logs/grid_sight_shard$i.log 2>&1 &
done
wait
# every row is cached now: this only publishes
$PY -m bench.real_meshes "${REAL[@]}" > logs/grid_sight_publish.log 2>&1

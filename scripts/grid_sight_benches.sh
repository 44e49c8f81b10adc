#!/usr/bin/env bash
# A field method with and without the scanners' lines of sight (issue: lines of sight, "each
# field method with and without the constraint, same run"), beside Poisson and poisson-hull on
# the real-mesh inputs with scanner poses, in SHARDS processes (one thread each), resumable
# through the row caches.
#   default: grid-prior on 40 inputs (--every 4) -> bench/results/real_meshes_grid_sight.json
#   METHOD=c2r3d EVERY=10 SHARDS=1 OUT=bench/results/real_meshes_c2r3d_sight.json \
#     scripts/grid_sight_benches.sh            (the paper's networks, 16 inputs)
#   SYNTHETIC=1 adds the synthetic test split (every EVERY_SYNTHETIC-th input, default 4: the 16
#     parts and 5 presets) -> bench/results/quality_<method>_sight.json (SYNTHETIC_OUT)
#   DATA_ROOT=/path/to/shared/data scripts/grid_sight_benches.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
DATA_ROOT=${DATA_ROOT:-../shared/data}
METHOD=${METHOD:-grid-prior}
EVERY=${EVERY:-4}
SHARDS=${SHARDS:-2}
OUT=${OUT:-bench/results/real_meshes_grid_sight.json}
TAG=$(basename "$OUT" .json)
mkdir -p logs
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
REAL=(--methods "$METHOD",poisson,poisson-hull --sight-lines auto,off --sight-methods "$METHOD"
      --every "$EVERY" --data-root "$DATA_ROOT" --out "$OUT" --figures "logs/figures_$TAG")
if [ "${SYNTHETIC:-0}" = 1 ]; then
  SYNTHETIC_OUT=${SYNTHETIC_OUT:-bench/results/quality_${METHOD//-/_}_sight.json}
  $PY -m bench.quality --methods "$METHOD",poisson,poisson-hull --sight-lines auto,off \
      --sight-methods "$METHOD" --every "${EVERY_SYNTHETIC:-4}" --no-samples --refine auto \
      --out "$SYNTHETIC_OUT" --figures "logs/figures_$TAG" > "logs/${TAG}_synthetic.log" 2>&1 &
fi
for ((i = 0; i < SHARDS; i++)); do
  $PY -m bench.real_meshes "${REAL[@]}" --shard "$i/$SHARDS" > "logs/${TAG}_shard$i.log" 2>&1 &
done
wait
# every row is cached now: this only publishes
$PY -m bench.real_meshes "${REAL[@]}" > "logs/${TAG}_publish.log" 2>&1

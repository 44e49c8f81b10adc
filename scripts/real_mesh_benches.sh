#!/usr/bin/env bash
# The real-mesh runs behind docs/adr/0002 (the default method), two processes (one thread each),
# resumable through the row cache (rerun after an interruption: finished rows are reused):
#   classical: poisson and implicit-hoppe on all 16 meshes x 5 presets x with/without poses
#              -> bench/results/real_meshes.json
#   default:   c2r3d with the same two on tripod-2 with poses (16 inputs)
#              -> bench/results/real_meshes_default.json
#   DATA_ROOT=/path/to/shared/data scripts/real_mesh_benches.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
DATA_ROOT=${DATA_ROOT:-../shared/data}
mkdir -p logs
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
CLASSICAL=(--methods poisson,implicit-hoppe --data-root "$DATA_ROOT"
           --out bench/results/real_meshes.json --figures docs/figures)
DEFAULT=(--methods c2r3d,poisson,implicit-hoppe --presets tripod-2 --poses with
         --data-root "$DATA_ROOT" --out bench/results/real_meshes_default.json --figures logs/figures)
# measuring runs (their own JSON goes to logs/; both append rows to the one cache)
$PY -m bench.real_meshes "${CLASSICAL[@]}" --out logs/real_classical.json --figures logs/figures \
    > logs/real_classical.log 2>&1 &
$PY -m bench.real_meshes --methods c2r3d --presets tripod-2 --poses with \
    --data-root "$DATA_ROOT" --out logs/real_c2r3d.json --figures logs/figures > logs/real_c2r3d.log 2>&1 &
wait
# every row is cached now: these only publish
$PY -m bench.real_meshes "${CLASSICAL[@]}" > logs/real_publish_classical.log 2>&1
$PY -m bench.real_meshes "${DEFAULT[@]}" > logs/real_publish_default.log 2>&1

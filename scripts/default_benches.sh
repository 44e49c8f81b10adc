#!/usr/bin/env bash
# The two quality runs behind docs/decisions.md 23 (the learned methods' defaults: 4 test-time
# views and refine=auto), two processes at a time (one thread each), resumable through the
# quality row cache (rerun this script after an interruption: finished rows are reused):
#   A  views 1 vs the default, refine on, 6 parts (one per third family) x 3 presets, with
#      Poisson and implicit-hoppe in the same run -> bench/results/quality_views.json
#   B  the full set (16 parts x 5 presets + the real samples) with the product's defaults:
#      c2r3d against Poisson, implicit-hoppe and ball pivoting -> bench/results/quality_default.json
# B reuses A's default-views rows (same inputs, settings and code).
#   scripts/default_benches.sh         # both, ~75 min on the 2-core CI machine
#   scripts/default_benches.sh B       # only B (~60-95 min)
#   EVERY=2 scripts/default_benches.sh B   # B on every second input (docs/decisions.md 27)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
mkdir -p logs
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
A=(--parts 0,3,6,9,12,15 --presets tripod-2-views,single-view,noisy --no-samples
   --methods c2r3d,poisson,implicit-hoppe --refine auto --views 1,default
   --out bench/results/quality_views.json --figures logs/figures)
B=(--methods c2r3d,poisson,implicit-hoppe,ball-pivoting --refine auto ${EVERY:+--every $EVERY}
   --out bench/results/quality_default.json --figures logs/figures)
RUNS=${1:-AB}
run_a() { [[ $RUNS == *A* ]]; }
run_b() { [[ $RUNS == *B* ]]; }
for i in 0 1; do
  ( if run_a; then $PY -m bench.quality "${A[@]}" --shard $i/2; fi
    if run_b; then $PY -m bench.quality "${B[@]}" --shard $i/2; fi ) > logs/default_shard$i.log 2>&1 &
done
wait
# every row is cached now: these only publish
if run_a; then $PY -m bench.quality "${A[@]}" > logs/default_publish_a.log 2>&1; fi
if run_b; then $PY -m bench.quality "${B[@]}" > logs/default_publish_b.log 2>&1; fi

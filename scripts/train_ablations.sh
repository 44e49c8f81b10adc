#!/usr/bin/env bash
# The session-3 occupancy runs: the full network and its three ablations (paper Table 6), each
# warm-started from the session-2 weights (commit 7350479) with the ablated modules removed, then
# trained the same steps on the same batches (same seed, same fixed shard set). Four processes
# at one thread each on a 2-core machine; resumable (rerun the script). See docs/training.md.
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${STEPS:-800}
DATA=${DATA:-data/ablate}     # a fixed set of train-split shards (symlinks), identical for all four
INIT=runs/init/session2-occupancy.pt
if [ ! -f "$INIT" ]; then
  mkdir -p runs/init
  git show 7350479:models/weights/occupancy.pt > "$INIT"
  git show 7350479:models/weights/occupancy.json > runs/init/session2-occupancy.json
fi
export OMP_WAIT_POLICY=PASSIVE OMP_NUM_THREADS=1
if [ -f /usr/lib/x86_64-linux-gnu/libjemalloc.so.2 ]; then
  export LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2 MALLOC_CONF=dirty_decay_ms:-1,muzzy_decay_ms:-1
fi
mkdir -p logs
for variant in full no_dc no_lsa no_ba; do
  ablate=$([ "$variant" = full ] && echo "" || echo "$variant")
  nohup .venv/bin/python -m models.train.occupancy --config light --run "runs/s3-$variant" \
    --init-from "$INIT" --ablate "$ablate" --steps "$STEPS" --lr 1e-3 --lr-final 5e-5 \
    --batch-size 4 --queries 1024 --no-bf16 --source shards --data-dir "$DATA" --val-dir data/val \
    --val-parts 8 --val-every 500 --log-every 10 --threads 1 --workers 1 --completion-share 0.5 \
    --seed 0 > "logs/s3-$variant.log" 2>&1 &
done
wait

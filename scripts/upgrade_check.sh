#!/usr/bin/env bash
# An upgrade is a decision with its figures: resolve the newest versions pyproject.toml allows into a
# scratch lock and venv, run the suite and the quick quality benches there, and print what changed.
# Nothing in the working tree changes; adopt the result with `cp $SCRATCH/lock.txt requirements/`.
set -euo pipefail
cd "$(dirname "$0")/.."
SCRATCH=${SCRATCH:-$(mktemp -d /tmp/c2r3d-upgrade.XXXX)}
UV=${UV:-.venv/bin/uv}
echo "scratch: $SCRATCH"
UV=$UV scripts/lock.sh "$SCRATCH/lock.txt"
diff <(grep -E '^[A-Za-z0-9]' requirements/lock.txt | cut -d' ' -f1) \
     <(grep -E '^[A-Za-z0-9]' "$SCRATCH/lock.txt" | cut -d' ' -f1) > "$SCRATCH/changes.diff" || true
echo "version changes (< locked, > newest allowed):"; cat "$SCRATCH/changes.diff"
python3 -m venv "$SCRATCH/venv"
"$SCRATCH/venv/bin/python" -m pip install -q --require-hashes --no-deps -r "$SCRATCH/lock.txt"
"$SCRATCH/venv/bin/python" -m pip install -q --no-deps --no-build-isolation -e .
status=0
VENV="$SCRATCH/venv" scripts/run_tests.sh || status=$?
"$SCRATCH/venv/bin/python" -m bench.quality --quick --out "$SCRATCH/quality_quick.json" \
  --figures "$SCRATCH/figures" || status=$?
"$SCRATCH/venv/bin/python" -m bench.real_meshes --quick --out "$SCRATCH/real_meshes_quick.json" \
  --figures "$SCRATCH/figures" || status=$?
echo "suite and quick benches with the newest versions: exit $status; results in $SCRATCH"
echo "compare with bench/results/quick/ before adopting $SCRATCH/lock.txt"
exit $status

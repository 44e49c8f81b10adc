#!/usr/bin/env bash
# Re-resolve requirements/lock.txt from pyproject.toml's ranges (runtime, worker and dev) and the build backend.
# torch is locked to the CPU wheel (pip finds it in /opt/wheels here; elsewhere add PyTorch's CPU index to pip),
# never to the CUDA build that a plain range would pick. An existing lock's pins are kept where
# the ranges allow them; pass uv's --upgrade-package NAME (or --upgrade) to move them.
# Usage: scripts/lock.sh [OUTPUT [UV-ARGS...]]
set -euo pipefail
cd "$(dirname "$0")/.."
OUTPUT=${1:-requirements/lock.txt}
shift || true
UV=${UV:-.venv/bin/uv}
if ! command -v "$UV" >/dev/null; then
  python3 -m pip install -q --user "uv==0.13.15" && UV=$(python3 -m site --user-base)/bin/uv
fi
FIND_LINKS=()
[ -d /opt/wheels ] && FIND_LINKS=(--find-links /opt/wheels)
"$UV" pip compile pyproject.toml requirements/build.in --extra worker --extra dev \
  --python-version 3.11 --python-platform x86_64-manylinux_2_35 \
  "${FIND_LINKS[@]}" \
  --override requirements/torch-cpu.txt \
  --generate-hashes --no-header --quiet -o "$OUTPUT" "$@"
echo "wrote $OUTPUT"

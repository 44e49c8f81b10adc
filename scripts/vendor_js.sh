#!/usr/bin/env bash
# Vendor the web page's JavaScript dependency (three.js) into service/static/vendor/ from npm.
#
# The output is committed, so users and CI need neither npm nor a network: run this only to
# change the pinned version. It fetches the package tarball with `npm pack` (the registry in
# your npm config), checks its integrity against the pinned SRI hash, copies the few files the
# page uses, and rewrites the addons' bare `from 'three'` import to a relative path so the
# page needs no import map (an inline import map would need a CSP hash).
#
# three is pinned to 0.183.x because @google/model-viewer 4.4 needs three ^0.183.0: whoever adds
# model-viewer later can share this copy (see ../shared/NOTES.md).
set -euo pipefail
THREE_VERSION="0.183.2"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
DEST="$ROOT/service/static/vendor/three"
ADDONS=(
  controls/OrbitControls.js
  loaders/GLTFLoader.js
  loaders/PLYLoader.js
  loaders/PCDLoader.js
  utils/BufferGeometryUtils.js
  utils/SkeletonUtils.js
)
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
(cd "$work" && npm pack --silent --json "three@$THREE_VERSION" > pack.json)
expected="$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))[0]["integrity"])' "$work/pack.json")"
registry="$(npm view "three@$THREE_VERSION" dist.integrity)"
[ "$expected" = "$registry" ] || { echo "integrity mismatch: $expected vs $registry" >&2; exit 1; }
tar xzf "$work/three-$THREE_VERSION.tgz" -C "$work"
pkg="$work/package"
rm -rf "$DEST"
mkdir -p "$DEST"
# flat, not build/: the repository's .gitignore ignores every build/ folder
cp "$pkg/build/three.module.min.js" "$pkg/build/three.core.min.js" "$DEST/"
cp "$pkg/LICENSE" "$DEST/LICENSE"
for f in "${ADDONS[@]}"; do
  mkdir -p "$DEST/addons/$(dirname "$f")"
  # addons/<dir>/<file>.js -> ../../three.module.min.js
  sed "s#from 'three';#from '../../three.module.min.js';#" "$pkg/examples/jsm/$f" > "$DEST/addons/$f"
  if grep -q "from 'three'" "$DEST/addons/$f"; then echo "unrewritten import in $f" >&2; exit 1; fi
done
{
  echo "# Vendored JavaScript (written by scripts/vendor_js.sh; do not edit)"
  echo
  echo "- three $THREE_VERSION from npm, MIT licence (LICENSE), tarball integrity \`$expected\`"
  echo "- files: three.module.min.js, three.core.min.js (from build/), addons/{$(IFS=,; echo "${ADDONS[*]}")}"
  echo "  (addons copied from examples/jsm/ with \`from 'three'\` rewritten to the relative path of three.module.min.js)"
  echo
  echo "sha256 of each file:"
  echo
  (cd "$DEST" && find . -name '*.js' | sort | xargs sha256sum | sed 's/^/    /')
} > "$DEST/VENDORED.md"
echo "vendored three $THREE_VERSION into $DEST"

#!/usr/bin/env bash
# Regenerates fuzz/seeds/<target>/ from the conformance vectors in llrp/tests/data (or $CONFORMANCE).
# Deterministic: running it twice gives identical files, so the committed seeds can be checked
# with `bash fuzz/make-seeds.sh && git diff --exit-code fuzz/seeds`.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
conf="${CONFORMANCE:-$here/../llrp/tests/data}"

[ -d "$conf" ] || { echo "conformance vectors not found (set CONFORMANCE=...)" >&2; exit 1; }
cargo run --quiet --release \
  --manifest-path "$here/seedgen/Cargo.toml" \
  --target-dir "$here/target/seedgen" \
  -- "$conf" "$here/seeds"

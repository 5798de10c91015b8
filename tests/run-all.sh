#!/usr/bin/env bash
# The README's test command: builds every binary first (the integration
# tests start the real processes), then runs every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
# tests/tests/viz.rs checks a recording with Python's MCAP readers and the
# live view with Foxglove's Node client (tests/viz/): fetch them once.
if ! python3 -c "import mcap, mcap_protobuf, foxglove_schemas_protobuf" >/dev/null 2>&1; then
  python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
    mcap==1.6.0 mcap-protobuf-support==0.6.0 foxglove-schemas-protobuf==0.4.0 \
    || echo "warning: could not install the Python MCAP packages; the viz test will fail" >&2
fi
if [ ! -d tests/viz/node_modules ]; then
  npm ci --prefix tests/viz --no-audit --no-fund --loglevel=error >/dev/null \
    || echo "warning: npm ci in tests/viz failed (Node.js and npm needed); the viz test will fail" >&2
fi
cargo build --release --workspace --bins --locked
cargo test --release --workspace --locked "$@"

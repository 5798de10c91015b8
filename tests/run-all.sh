#!/usr/bin/env bash
# The README's test command: builds every binary first (the integration
# tests start the real processes), then runs every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --bins --locked
cargo test --release --workspace --locked "$@"

#!/usr/bin/env bash
# The whole test suite: the pure-Rust core first (no Python involved), then pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test -p dsmotion-core --quiet
python -m pytest -q tests "$@"

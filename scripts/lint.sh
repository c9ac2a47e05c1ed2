#!/usr/bin/env bash
# Format and lint gates (CI runs them after the test suite): rustfmt, clippy with warnings as
# errors, ruff's checks and ruff's formatter, over every Rust target and every Python file.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --all --check
cargo clippy --workspace --all-targets --quiet -- -D warnings
ruff check python tests scripts benches
ruff format --check python tests scripts benches
python scripts/longest_functions.py --help >/dev/null
echo "lint: cargo fmt, clippy -D warnings, ruff check, ruff format: clean"

#!/usr/bin/env bash
# The whole test suite, from nothing: installs the Python venv for the interop tests
# (tools/setup-python.sh, reused when present), checks that the factory still builds without
# the trainer (no libtorch), then runs every Rust test in release mode.
set -euo pipefail
cd "$(dirname "$0")/.."
PCMF_PYTHON="$(bash tools/setup-python.sh)"
export PCMF_PYTHON
cargo check --release --no-default-features --all-targets
cargo test --release "$@"

#!/usr/bin/env bash
# The whole test suite, from nothing: installs the Python venv for the interop tests
# (tools/setup-python.sh, reused when present), checks formatting and lints (rustfmt.toml;
# the allowed lints are listed with their reasons in Cargo.toml), checks that the factory
# still builds without the trainer (no libtorch), then runs every Rust test in release mode.
set -euo pipefail
cd "$(dirname "$0")/.."
PCMF_PYTHON="$(bash tools/setup-python.sh)"
export PCMF_PYTHON
# rustfmt and clippy are rustup components of the toolchain (installed by its default profile).
if cargo fmt --version > /dev/null 2>&1; then cargo fmt --check; else echo "test.sh: no rustfmt component: formatting not checked" >&2; fi
if cargo clippy --version > /dev/null 2>&1; then
  cargo clippy --release --all-targets -- -D warnings
  cargo clippy --release --no-default-features --all-targets -- -D warnings
else
  echo "test.sh: no clippy component: lints not checked" >&2
fi
cargo test --release "$@"

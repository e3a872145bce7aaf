#!/usr/bin/env bash
# The main job from a fresh clone, in one command: installs what it needs
# (tools/setup-python.sh: the venv with libtorch, idempotent), builds pcmf in release mode and
# runs `pcmf demo` with the arguments given (e.g. --out DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup-python.sh > /dev/null
cargo build --release
exec target/release/pcmf demo "$@"

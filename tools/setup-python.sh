#!/usr/bin/env bash
# Creates (once) the project's Python venv, outside the checkout so that fresh clones reuse it:
#   - zarr-python 3.1.6 (the newest for Python 3.11) for the store interop tests;
#   - torch 2.13.0 (the PyPI wheel, the only libtorch reachable here, and the exact version
#     tch 0.26 expects) with safetensors: its libtorch is what the trainer links, and the
#     Python PVCNN (tools/pvcnn.py) runs on it;
# then points `.libtorch` in the checkout at the wheel's libtorch, which `.cargo/config.toml`
# hands to torch-sys as LIBTORCH (so a plain `cargo build` / `cargo test` works afterwards).
# Idempotent. Prints the venv's python path on stdout.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
venv="${PCMF_PY_VENV:-$HOME/.cache/pcm-factory/py-venv}"
stamp="$venv/.pcmf-ready-zarr-3.1.6-torch-2.13.0"
if [ ! -f "$stamp" ]; then
  [ -x "$venv/bin/python" ] || python3 -m venv "$venv" >&2
  echo "setup-python: installing zarr 3.1.6 and torch 2.13.0 (about 4.7 GB, once) into $venv" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check \
    "zarr==3.1.6" "numpy<3" "torch==2.13.0" "safetensors>=0.4" >&2
  touch "$stamp"
fi
torch_dir="$("$venv/bin/python" -c 'import torch, os; print(os.path.dirname(torch.__file__))')"
if [ "$(readlink "$repo/.libtorch" 2>/dev/null)" != "$torch_dir" ]; then
  ln -sfn "$torch_dir" "$repo/.libtorch"
fi
echo "$venv/bin/python"

#!/usr/bin/env bash
# Creates (once) the Python venv the interop tests use: zarr-python 3.1.6, the newest for
# Python 3.11. It lives outside the checkout so that fresh clones reuse it.
# Prints the venv's python path on stdout.
set -euo pipefail
venv="${PCMF_PY_VENV:-$HOME/.cache/pcm-factory/py-venv}"
stamp="$venv/.pcmf-ready-zarr-3.1.6"
if [ ! -f "$stamp" ]; then
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check "zarr==3.1.6" "numpy<3" >&2
  touch "$stamp"
fi
echo "$venv/bin/python"

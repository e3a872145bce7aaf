#!/usr/bin/env bash
# One part of a store: `pcmf build --part PART/PARTS`, then, when this part was the last to
# finish, the store's counts. Used by the Slurm, Kubernetes and GNU parallel scripts beside it.
#   build-part.sh CONFIG OUT PART PARTS [THREADS]
# PCMF_BIN names the binary (default: pcmf on PATH).
set -euo pipefail
config="$1" out="$2" part="$3" parts="$4" threads="${5:-}"
pcmf="${PCMF_BIN:-pcmf}"
args=(build --config "$config" --out "$out" --part "$part/$parts")
[ -n "$threads" ] && args+=(--threads "$threads")
summary="$("$pcmf" "${args[@]}")"
echo "$summary"
if grep -q ', store complete$' <<< "$summary"; then
  "$pcmf" inspect "$out"
fi

#!/usr/bin/env bash
# Disparity recovery through the user's path (pcmf eval with disparity networks): test maps
# q = a / d + c of the truth, a ~ logU(0.5, 2), c = k median(1 / d), scored after a scale-only
# fit of the recovered depth beside the plain inversion 1 / q (the "input" column), the
# constant predictor and the true correction:
#   1. the store's held-out renders, crops 1 / 0.7 / 0.5, k ~ U(0.05, 1) and k = 0;
#   2. the 18 real frames of five sensors in ../shared/data/real/validation, the same, and
#      uncropped at fixed k = 0.1, 0.3, 1.
# Then the targets (tools/disparity_targets.py), the depth networks' median vFOV error on the
# same frames taken from DEPTH_RUN/bench-recovery when it is there (tools/bench-recovery.sh).
#   bash tools/bench-disparity.sh [RUN_DIR=out/demo-disparity] [DEPTH_RUN=out/demo] [EVAL_ARGS...]
# EVAL_ARGS go to every `pcmf eval` (e.g. --focal-views 1); BENCH_OUT=DIR writes the reports
# there instead of RUN_DIR/bench-disparity, DEPTH_BENCH=DIR reads the depth bench from there.
set -euo pipefail
cd "$(dirname "$0")/.."
run="${1:-out/demo-disparity}"
depth_run="${2:-out/demo}"
real="../shared/data/real"
if [ -n "${PCMF_BIN:-}" ]; then pcmf=("$PCMF_BIN"); else pcmf=(cargo run --release --quiet --); fi
out="${BENCH_OUT:-$run/bench-disparity}"
nets=(--shift-model "$run/shift" --focal-model "$run/focal" --map disparity "${@:3}")
validation=()
for s in sun3d nyu replica redwood tum; do validation+=(--source "3dmatch:$real/validation/$s"); done
"${pcmf[@]}" eval --quiet --store "$run/store.zarr" "${nets[@]}" --crop 1,0.7,0.5 --shift-share 0.05,1 --out "$out/renders" > /dev/null
"${pcmf[@]}" eval --quiet --store "$run/store.zarr" "${nets[@]}" --crop 1,0.7,0.5 --shift-share 0 --out "$out/renders-c0" > /dev/null
"${pcmf[@]}" eval --quiet "${validation[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-share 0.05,1 --out "$out/validation" > /dev/null
"${pcmf[@]}" eval --quiet "${validation[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-share 0 --out "$out/validation-c0" > /dev/null
# The validation frames as they are (crop 1) at fixed disparity shifts k.
for k in 0.1 0.3 1; do
  "${pcmf[@]}" eval --quiet "${validation[@]}" "${nets[@]}" --shift-share "$k" --out "$out/validation-k$k" > /dev/null
done
for d in renders renders-c0 validation validation-c0; do
  echo "### $d"
  grep -E '^\| ' "$out/$d/report.md" | grep -vE '^\|---|^\| -?[0-9.]+ \.\. -?[0-9.]+ \| [0-9]+ \| [0-9.]+ % \| [0-9.]+ % \(' || true
  echo
done
echo "### targets of the default recovery (auto) on disparity maps"
python3 tools/disparity_targets.py "$out" "${DEPTH_BENCH:-$depth_run/bench-recovery}"
echo "reports: $out/*/report.md"

#!/usr/bin/env bash
# Shift and focal recovery through the user's path (pcmf eval), same networks, same run:
#   1. the store's held-out renders, D* from the training distribution;
#   2. the same frames with no shift (b = 0): the correction must not damage a right map;
#   3. the real frames of ../shared/data/real (7-Scenes, Taskonomy, Ken Burns; crops 1, 0.7,
#      0.5), which the networks never saw, with metric shifts b ~ U(0.5, 4) m, and with b = 0.
# Prints each run's overall row (AbsRel of the input, of the network's correction and of the
# constant predictor's, with the share of the input's AbsRel removed) and the focal rows.
#   bash tools/bench-recovery.sh [RUN_DIR=out/demo]
# RUN_DIR holds store.zarr, shift/ and focal/ (as `pcmf demo` leaves them).
set -euo pipefail
cd "$(dirname "$0")/.."
run="${1:-out/demo}"
real="../shared/data/real"
pcmf=(cargo run --release --quiet --)
out="$run/bench-recovery"
nets=(--shift-model "$run/shift" --focal-model "$run/focal")
sources=(--source "3dmatch:$real/7scenes" --source "taskonomy:$real/taskonomy" --source "kenburns:$real/kenburns")
summary() {
  echo "### $1"
  grep -E '^\| (all|crop [0-9.]+|network|the [0-9]+-degree|best constant) ' "$2/report.md" || true
  echo
}
"${pcmf[@]}" eval --quiet --store "$run/store.zarr" "${nets[@]}" --out "$out/renders" > /dev/null
"${pcmf[@]}" eval --quiet --store "$run/store.zarr" "${nets[@]}" --shift-m 0 --out "$out/renders-b0" > /dev/null
"${pcmf[@]}" eval --quiet "${sources[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m 0.5,4 --out "$out/real" > /dev/null
"${pcmf[@]}" eval --quiet "${sources[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m 0 --out "$out/real-b0" > /dev/null
echo "columns: maps | n | AbsRel input | network (change) | constant shift (change) | true target | T L1 network | T L1 constant"
echo "targets: the network's change <= -40 % on renders and on real frames; b = 0 stays <= 3 % AbsRel"
echo
summary "held-out renders, D* from the training distribution" "$out/renders"
summary "held-out renders, b = 0" "$out/renders-b0"
summary "real frames (never seen), crops 1 / 0.7 / 0.5, b ~ U(0.5, 4) m" "$out/real"
summary "real frames, crops 1 / 0.7 / 0.5, b = 0" "$out/real-b0"
echo "reports: $out/*/report.md"

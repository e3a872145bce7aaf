#!/usr/bin/env bash
# Shift and focal recovery through the user's path (pcmf eval), same networks, same run:
#   1. the store's held-out renders, D* from the training distribution;
#   2. the same frames with no shift (b = 0): the correction must not damage a right map;
#   3. the real frames of ../shared/data/real (7-Scenes, Taskonomy, Ken Burns; crops 1, 0.7,
#      0.5), which the networks never saw, with metric shifts b ~ U(0.5, 4) m, and with b = 0;
#   4. the 18 real frames of five sensors in ../shared/data/real/validation (3DMatch-style
#      sequences: Asus Xtion, Kinect v1, Replica scan renders, Redwood, TUM), crops 1, 0.7,
#      0.5, b ~ U(0.5, 4) m and b = 0, with a row per sensor;
#   5. the paper's hard cases (scenes/hard-cases.toml: one wall, steep down-looking views,
#      FOVs 15-130 degrees), 40 renders, reported apart.
# Every map goes through each recovery (networks in the reference's order and converged,
# the plane solver, both, auto: the default). Prints each run's overall, crop and source rows
# (AbsRel of the input and
# of each recovery's correction, the constant predictor's, with the share of the input's
# AbsRel removed), the focal rows from 60 degrees (errors and AUC at 1 / 5 / 10 degrees, with
# the guess and the best constant FOV) and the sweep over initial FOVs 20-70 degrees.
# and the reliability tables (error by the plane solver's confidence), then the targets of the
# default recovery on the real frames.
#   bash tools/bench-recovery.sh [RUN_DIR=out/demo] [EVAL_ARGS...]
# RUN_DIR holds store.zarr, shift/ and focal/ (as `pcmf demo` leaves them); EVAL_ARGS go to
# every `pcmf eval` (e.g. --focal-views 1); BENCH_OUT=DIR writes the reports there instead of
# RUN_DIR/bench-recovery.
set -euo pipefail
cd "$(dirname "$0")/.."
run="${1:-out/demo}"
real="../shared/data/real"
# PCMF_BIN=path runs a built pcmf instead of cargo run (e.g. a copy, while the tree changes).
if [ -n "${PCMF_BIN:-}" ]; then pcmf=("$PCMF_BIN"); else pcmf=(cargo run --release --quiet --); fi
out="${BENCH_OUT:-$run/bench-recovery}"
nets=(--shift-model "$run/shift" --focal-model "$run/focal" "${@:2}")
sources=(--source "3dmatch:$real/7scenes" --source "taskonomy:$real/taskonomy" --source "kenburns:$real/kenburns")
validation=()
for s in sun3d nyu replica redwood tum; do validation+=(--source "3dmatch:$real/validation/$s"); done
summary() {
  # Every table row but the true-shift bins and the separators.
  echo "### $1"
  grep -E '^\| ' "$2/report.md" | grep -vE '^\|---|^\| -?[0-9.]+ \.\. -?[0-9.]+ \| [0-9]+ \| [0-9.]+ % \| [0-9.]+ % \(' || true
  echo
}
"${pcmf[@]}" eval --quiet --store "$run/store.zarr" "${nets[@]}" --out "$out/renders" > /dev/null
"${pcmf[@]}" eval --quiet --store "$run/store.zarr" "${nets[@]}" --shift-m 0 --out "$out/renders-b0" > /dev/null
"${pcmf[@]}" eval --quiet "${sources[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m 0.5,4 --out "$out/real" > /dev/null
"${pcmf[@]}" eval --quiet "${sources[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m 0 --out "$out/real-b0" > /dev/null
"${pcmf[@]}" eval --quiet "${validation[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m 0.5,4 --out "$out/validation" > /dev/null
"${pcmf[@]}" eval --quiet "${validation[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m 0 --out "$out/validation-b0" > /dev/null
"${pcmf[@]}" eval --quiet --source "scene:scenes/hard-cases.toml#40" "${nets[@]}" --out "$out/hard-cases" > /dev/null
summary "held-out renders, D* from the training distribution" "$out/renders"
summary "held-out renders, b = 0" "$out/renders-b0"
summary "real frames (never seen), crops 1 / 0.7 / 0.5, b ~ U(0.5, 4) m" "$out/real"
summary "real frames, crops 1 / 0.7 / 0.5, b = 0" "$out/real-b0"
summary "validation frames of five sensors, crops 1 / 0.7 / 0.5, b ~ U(0.5, 4) m" "$out/validation"
summary "validation frames of five sensors, crops 1 / 0.7 / 0.5, b = 0" "$out/validation-b0"
summary "hard cases (scenes/hard-cases.toml), 40 renders, D* from the training distribution" "$out/hard-cases"
echo "### targets of the default recovery (auto)"
python3 tools/recovery_targets.py "$out"
echo "reports: $out/*/report.md"

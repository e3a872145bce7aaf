#!/usr/bin/env bash
# The focal (and shift) targets of a trained pair through the user's path (pcmf eval, the code
# pcmf infer runs), on maps no training here has seen, each with the constants beside it:
#   1. the shared validation frames of four sensors without SUN3D (NYU's Kinect v1, Replica,
#      Redwood, TUM; configs/real-mix.toml trains on SUN3D's room), crops 1 / 0.7 / 0.5, metric
#      shifts b ~ U(0.5, 4) m and b = 0, a row per sensor;
#   2. the dense real scene groups configs/real-mix.toml holds out (Kinect v1, a RealSense-class
#      tabletop camera, PhoXi, Azure Kinect, ETH3D outdoors), the same crops and shifts;
#   3. the run's held-out renders (its store's held-out frames of the rendered sources), D*
#      over the paper's U(-0.25, 0.8) whatever range the shift network was trained on (the
#      same maps for every pair), and b = 0.
# Every map is recovered from 60 degrees, the validation frames also from every initial FOV
# 20-70 (the sweep); then
# tools/focal_targets.py prints the networks alone (--focal-method net: passes until the focal
# settles) against the best constant FOV, the default recovery's vFOV and focal errors, and
# the shift targets.
#   bash tools/bench-focal.sh [RUN_DIR=out/demo-real-mix] [EVAL_ARGS...]
# RUN_DIR holds store.zarr and the networks: those its models.json names (as `pcmf demo` leaves
# it, every focal seed of `--focal-seeds N` among them), else shift/ and focal/; BENCH_OUT=DIR
# writes the reports there instead of RUN_DIR/bench-focal; PCMF_BIN=path runs a built pcmf;
# FOCAL_MODEL=A,B,... scores those focal networks (an ensemble) instead, with the run's shift
# network; SWEEP_ALL=1 runs the sweep on the held-out real groups and the renders too (about
# six times their time).
set -euo pipefail
cd "$(dirname "$0")/.."
run="${1:-out/demo-real-mix}"
real="../shared/data/real"
if [ -n "${PCMF_BIN:-}" ]; then pcmf=("$PCMF_BIN"); else pcmf=(cargo run --release --quiet --); fi
out="${BENCH_OUT:-$run/bench-focal}"
if [ -n "${FOCAL_MODEL:-}" ]; then
  nets=(--shift-model "$run/shift" --focal-model "$FOCAL_MODEL")
elif [ -f "$run/models.json" ]; then
  nets=(--run "$run")   # the networks the demo evaluated, no others
else
  nets=(--shift-model "$run/shift" --focal-model "$run/focal")
fi
nets+=("${@:2}")
quick=(--no-sweep)
[ "${SWEEP_ALL:-}" = 1 ] && quick=()
validation=()
for s in nyu replica redwood tum; do validation+=(--source "3dmatch:$real/validation/$s"); done
held=()
for s in tum-fr1xyz uoc-tabletopdemo gqcnn-phoxi graspnet-example eth3d-playground; do held+=(--source "3dmatch:$real/train/$s"); done
"${pcmf[@]}" eval --quiet "${validation[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m 0.5,4 --out "$out/validation" > /dev/null
"${pcmf[@]}" eval --quiet "${validation[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m 0 --out "$out/validation-b0" > /dev/null
# The larger sets from 60 degrees only unless SWEEP_ALL=1 (no sweep: a sixth of the time).
"${pcmf[@]}" eval --quiet "${quick[@]}" "${held[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m 0.5,4 --out "$out/held-out-real" > /dev/null
"${pcmf[@]}" eval --quiet "${quick[@]}" "${held[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m 0 --out "$out/held-out-real-b0" > /dev/null
"${pcmf[@]}" eval --quiet "${quick[@]}" --store "$run/store.zarr" --only rendered "${nets[@]}" --shift-draw=-0.25,0.8 --out "$out/renders" > /dev/null
"${pcmf[@]}" eval --quiet "${quick[@]}" --store "$run/store.zarr" --only rendered "${nets[@]}" --shift-m 0 --out "$out/renders-b0" > /dev/null
python3 tools/focal_targets.py "$out"
echo "reports: $out/*/report.md"

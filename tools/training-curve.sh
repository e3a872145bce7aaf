#!/usr/bin/env bash
# What more training buys, through the user's path: trains one network of a run at several
# epoch counts (the other network fixed, the run's own), evaluates each pair with pcmf eval on
# the shared validation frames (five sensors, crops 1 / 0.7 / 0.5) with a metric shift
# b ~ U(0.5, 4) m and with none, and prints one row per point: the converged networks' and
# the default recovery's figures beside the constant predictor's and the best constant FOV.
#
#   tools/training-curve.sh RUN_DIR TASK EPOCHS...
#   e.g. tools/training-curve.sh out/demo focal 5 11 22
#
# RUN_DIR holds store.zarr, shift/ and focal/ (as `pcmf demo` leaves them); points go to
# RUN_DIR/curve/TASK-EPOCHS and are reused on a rerun. Environment: PCMF (binary, default
# target/release/pcmf), REAL (default ../shared/data/real).
set -euo pipefail
if [ $# -lt 3 ]; then
    echo "usage: tools/training-curve.sh RUN_DIR TASK EPOCHS..." >&2
    exit 2
fi
run=$1 task=$2
shift 2
pcmf=${PCMF:-target/release/pcmf}
real=${REAL:-../shared/data/real}
validation=()
for s in sun3d nyu replica redwood tum; do validation+=(--source "3dmatch:$real/validation/$s"); done
points=()
for epochs in "$@"; do
    d=$run/curve/$task-$epochs
    if ! { [ -f "$d/last.json" ] && grep -Eq "\"epoch\": *$epochs,?$" "$d/last.json"; }; then
        "$pcmf" train --task "$task" --store "$run/store.zarr" --preset tiny --epochs "$epochs" --out "$d" --resume --quiet
    fi
    if [ "$task" = shift ]; then nets=(--shift-model "$d" --focal-model "$run/focal"); else nets=(--shift-model "$run/shift" --focal-model "$d"); fi
    for b in "0.5,4 shifted" "0 b0"; do
        set -- $b
        [ -f "$d/eval-$2/report.json" ] || "$pcmf" eval --quiet "${validation[@]}" "${nets[@]}" --crop 1,0.7,0.5 --shift-m "$1" --out "$d/eval-$2" > /dev/null
    done
    points+=("$epochs:$d")
done
python3 - "$task" "${points[@]}" <<'PY'
import json, sys
task, points = sys.argv[1], sys.argv[2:]
row = lambda rows, k: next(r for r in rows if r["key"] == k)
print(f"| {task} epochs | shifted: input | networks, converged | auto (default) | constant shift | b = 0: networks | auto | focal, shifted: networks median vFOV error | auto | best constant FOV | b = 0: networks | auto |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|")
for p in points:
    epochs, d = p.split(":", 1)
    s, z = (json.load(open(f"{d}/eval-{n}/report.json")) for n in ("shifted", "b0"))
    o, o0 = s["shift_rows"][0], z["shift_rows"][0]
    f, f0 = s["focal_rows"], z["focal_rows"]
    pc = lambda x: f"{100 * x:.2f} %"
    print(f"| {epochs} | {pc(o['absrel_input'])} | {pc(o['absrel_converge'])} | {pc(o['absrel_corrected'])} | {pc(o['absrel_constant'])} | {pc(o0['absrel_converge'])} | {pc(o0['absrel_corrected'])} "
          f"| {row(f, 'converge')['fov_median']:.2f} | {row(f, 'auto')['fov_median']:.2f} | {row(f, 'constant')['fov_median']:.2f} | {row(f0, 'converge')['fov_median']:.2f} | {row(f0, 'auto')['fov_median']:.2f} |")
PY

#!/usr/bin/env bash
# A study's evaluation before and after `pcmf eval --methods`, in one run: each evaluation set
# of configs/study-real-sources.toml (the validation frames at crops 1 / 0.7 / 0.5 with metric
# shifts b ~ U(0.5, 4) m and b = 0, and 60 of the run's held-out frames with D* from the
# training distribution; from 60 degrees, no sweep, as the study evaluates) scored by one
# trained pair twice: every recovery as a study ran them before (reference, converge, planes,
# both, auto) and only the default (`--methods auto --no-gallery`, as `pcmf study` asks now).
# Prints the wall time of each and checks that every figure the study reports is the same bit
# for bit.
#   bash tools/bench-study-eval.sh [RUN_DIR=out/demo-real-mix]
# RUN_DIR holds store.zarr, shift/ and focal/; BENCH_OUT=DIR writes the reports there instead of
# RUN_DIR/bench-study-eval; PCMF_BIN=path runs a built pcmf.
set -euo pipefail
cd "$(dirname "$0")/.."
run="${1:-out/demo-real-mix}"
out="${BENCH_OUT:-$run/bench-study-eval}"
if [ -n "${PCMF_BIN:-}" ]; then pcmf=("$PCMF_BIN"); else cargo build --release --quiet; pcmf=(target/release/pcmf); fi
nets=(--shift-model "$run/shift" --focal-model "$run/focal")
validation=()
for s in ../shared/data/real/validation/*/; do validation+=(--source "3dmatch:${s%/}"); done
sets=(
  "validation|${validation[*]} --crop 1,0.7,0.5 --shift-m 0.5,4"
  "validation-b0|${validation[*]} --crop 1,0.7,0.5 --shift-m 0"
  "held-out|--store $run/store.zarr --max-frames 60"
)
mkdir -p "$out"
rm -f "$out/times.txt.tmp"
for entry in "${sets[@]}"; do
  name="${entry%%|*}"
  read -r -a args <<< "${entry#*|}"
  for mode in all auto; do
    extra=(--no-gallery)
    [ "$mode" = auto ] && extra+=(--methods auto)
    start=$(date +%s.%N)
    "${pcmf[@]}" eval --quiet --no-sweep "${args[@]}" "${nets[@]}" "${extra[@]}" --out "$out/$name-$mode" > /dev/null
    echo "$name $mode $start $(date +%s.%N)" >> "$out/times.txt.tmp"
  done
done
mv "$out/times.txt.tmp" "$out/times.txt"
python3 - "$out" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
times = {}
for line in (out / "times.txt").read_text().split("\n"):
    if line:
        name, mode, start, end = line.split()
        times[(name, mode)] = float(end) - float(start)
def figures(r):
    # What a study's report prints of each set (src/workflows/study/report.rs).
    o = r["shift_rows"][0]
    rows = {f["key"]: f for f in r["focal_rows"]}
    return {"absrel": o["absrel_corrected"], "absrel-constant": o["absrel_constant"], "absrel-input": o["absrel_input"],
            "focal-error": rows["auto"]["rel_median"], "fov-error": rows["auto"]["fov_median"], "auc": rows["auto"]["auc"][2],
            "fov-error-guess": rows["guess"]["fov_median"], "fov-error-constant": rows["constant"]["fov_median"]}
print("| set | maps | every recovery (s) | the default only (s) | speed-up | the study's figures |")
print("|---|---|---|---|---|---|")
total = [0.0, 0.0]
ok = True
for name in ["validation", "validation-b0", "held-out"]:
    a = json.loads((out / f"{name}-all" / "report.json").read_text())
    b = json.loads((out / f"{name}-auto" / "report.json").read_text())
    fa, fb = figures(a), figures(b)
    same = fa == fb and [m for f in a["per_frame"] for m in f["methods"] if m["key"] == "auto"] == [f["methods"][0] for f in b["per_frame"]]
    ok &= same
    ta, tb = times[(name, "all")], times[(name, "auto")]
    total[0] += ta; total[1] += tb
    print(f"| {name} | {a['frames']} | {ta:.1f} | {tb:.1f} | {ta / tb:.2f}x | {'the same, bit for bit' if same else 'DIFFERENT'} |")
print(f"| all | | {total[0]:.1f} | {total[1]:.1f} | {total[0] / total[1]:.2f}x | |")
sys.exit(0 if ok else 1)
PY

#!/usr/bin/env bash
# One training run varies: to compare two training sets, train the demo's two networks on each
# store with several seeds and evaluate every pair through the user's path (pcmf eval) on the
# shared real frames, with the test perturbations fixed. Prints one line per seed, the mean and
# the standard deviation over the seeds.
#
#   tools/seed-study.sh STORE OUT SEED...
#   e.g. tools/seed-study.sh out/demo/store.zarr out/seeds-default 0 1 2
#
# Environment: PCMF (binary, default target/release/pcmf), REAL (default ../shared/data/real),
# THREADS (compute threads per training, default all cores). Finished trainings and
# evaluations are kept and reused on a rerun.
set -euo pipefail
if [ $# -lt 3 ]; then
    echo "usage: tools/seed-study.sh STORE OUT SEED..." >&2
    exit 2
fi
store=$1 out=$2
shift 2
pcmf=${PCMF:-target/release/pcmf}
real=${REAL:-../shared/data/real}
threads=()
[ -n "${THREADS:-}" ] && threads=(--threads "$THREADS")
sources=(--source "3dmatch:$real/7scenes" --source "taskonomy:$real/taskonomy" --source "kenburns:$real/kenburns" --crop 1,0.7,0.5)

# 24 shift and 11 focal epochs, tiny preset: the budget the render-set comparisons of docs/sensors.md were measured with.
train() { # task epochs dir seed
    local dir=$1/$2
    if [ -f "$dir/last.json" ] && grep -Eq "\"epoch\": *$3,?$" "$dir/last.json"; then return; fi
    "$pcmf" train --task "$2" --store "$store" --config "$1/train.toml" --epochs "$3" --out "$dir" --resume --quiet "${threads[@]}"
}

for seed in "$@"; do
    d=$out/seed-$seed
    mkdir -p "$d"
    printf '# Written by tools/seed-study.sh: the tiny preset with this seed.\nseed = %s\n' "$seed" >"$d/train.toml"
    train "$d" shift 24
    train "$d" focal 11
    for test in "s0 --shift-m 0.5,4 --seed 0" "s1 --shift-m 0.5,4 --seed 1" "b0 --shift-m 0"; do
        set -- $test
        name=$1
        shift
        [ -f "$d/real-$name/report.json" ] && continue
        "$pcmf" eval "${sources[@]}" "$@" --shift-model "$d/shift" --focal-model "$d/focal" --out "$d/real-$name" --quiet
    done
done

python3 - "$out" <<'EOF'
import json, pathlib, statistics, sys
out = pathlib.Path(sys.argv[1])
rows = []
for d in sorted(out.glob("seed-*"), key=lambda p: int(p.name[5:])):
    r = {t: json.loads((d / f"real-{t}" / "report.json").read_text()) for t in ("s0", "s1", "b0") if (d / f"real-{t}" / "report.json").exists()}
    if len(r) < 3:
        continue
    shift = [100 * r[t]["shift_rows"][0]["absrel_reference"] for t in ("s0", "s1", "b0")]
    const = [100 * r[t]["shift_rows"][0]["absrel_constant"] for t in ("s0", "s1", "b0")]
    focal = [next(x["fov_median"] for x in r[t]["focal_rows"] if x["key"] == "reference") for t in ("s0", "s1", "b0")]
    rows.append((d.name, shift, const, focal))
print("AbsRel % (networks, reference order; constant shift) and median |vFOV error| deg, tests s0 / s1 / b0")
for name, s, c, f in rows:
    print(f"{name:>8}: AbsRel {s[0]:5.2f} {s[1]:5.2f} {s[2]:5.2f} (constant {c[0]:5.2f} {c[1]:5.2f} {c[2]:5.2f}) | focal {f[0]:5.2f} {f[1]:5.2f} {f[2]:5.2f}")
if rows:
    m = lambda i, k: statistics.mean(r[i][k] for r in rows)
    sd = lambda i, k: statistics.stdev([r[i][k] for r in rows]) if len(rows) > 1 else float("nan")
    print(f"{'mean':>8}: AbsRel {m(1,0):5.2f} {m(1,1):5.2f} {m(1,2):5.2f} (constant {m(2,0):5.2f} {m(2,1):5.2f} {m(2,2):5.2f}) | focal {m(3,0):5.2f} {m(3,1):5.2f} {m(3,2):5.2f}   ({len(rows)} seeds)")
    print(f"{'sd':>8}: AbsRel {sd(1,0):5.2f} {sd(1,1):5.2f} {sd(1,2):5.2f}                              | focal {sd(3,0):5.2f} {sd(3,1):5.2f} {sd(3,2):5.2f}")
EOF

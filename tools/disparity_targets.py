#!/usr/bin/env python3
"""The targets of the default recovery (`auto`) on disparity maps, read from the reports
that tools/bench-disparity.sh leaves: the recovered depth's mean AbsRel against the plain
inversion 1 / q of the shifted maps (target: at most half), the AbsRel left on maps with
c = 0 (<= 2 %), and the median |vertical FOV error| from 60 degrees beside the depth
networks' on the same frames (no worse), when DEPTH_BENCH (tools/bench-recovery.sh's output)
has them; then the uncropped validation frames at fixed shifts k, every recovery beside
the plain inversion.

    python3 tools/disparity_targets.py OUT/bench-disparity [DEPTH_RUN/bench-recovery]
"""
import sys
from pathlib import Path

from recovery_targets import load, row

# (label, shifted run, unshifted run, the depth bench's runs on the same frames)
SETS = [
    ("held-out renders", "renders", "renders-c0", ["renders", "renders-b0"]),
    ("validation frames (five sensors)", "validation", "validation-c0", ["validation", "validation-b0"]),
]
MAIN = "auto"


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/demo-disparity/bench-disparity")
    depth = Path(sys.argv[2]) if len(sys.argv) > 2 else None
    print("| maps | shifted: plain inversion -> auto (target: at most half) | c = 0: auto (target <= 2 %) | median vFOV error from 60 deg: disparity / depth networks (no worse) | sources made worse |")
    print("|---|---|---|---|---|")
    for label, shifted, unshifted, depth_runs in SETS:
        s, z = load(out / shifted), load(out / unshifted)
        if s is None or z is None:
            continue
        o, o0 = s["shift_rows"][0], z["shift_rows"][0]
        ratio = o["absrel_corrected"] / o["absrel_input"]
        fov = row(s["focal_rows"], MAIN)["fov_median"]
        ref = [load(depth / r) for r in depth_runs] if depth else []
        ref = [row(r["focal_rows"], MAIN)["fov_median"] for r in ref if r is not None]
        ok = lambda c: "yes" if c else "NO"
        fov_cell = f"{fov:.2f} / {ref[0]:.2f} ({ok(fov <= ref[0])})" if ref else f"{fov:.2f} / -"
        worse = [r["label"].removeprefix("source ") for r in s.get("source_rows", []) if r["absrel_corrected"] > r["absrel_input"]]
        print(
            f"| {label} | {100 * o['absrel_input']:.2f} % -> {100 * o['absrel_corrected']:.2f} % ({100 * ratio:.0f} % of it, {ok(ratio <= 0.5)}) "
            f"| {100 * o0['absrel_corrected']:.2f} % ({ok(o0['absrel_corrected'] <= 0.02)}) | {fov_cell} | {', '.join(worse) or 'none'} |"
        )


def fixed_shifts(out):
    """The validation frames (crop 1) at fixed k: plain inversion against every recovery."""
    runs = [(k, load(out / f"validation-k{k}")) for k in ["0.1", "0.3", "1"]]
    runs = [(k, r) for k, r in runs if r is not None]
    if not runs:
        return
    keys = [("reference", "absrel_reference"), ("converge", "absrel_converge"), ("planes", "absrel_planes"), ("auto", "absrel_corrected")]
    print()
    print("| disparity shift k | plain inversion 1/q | " + " | ".join(k for k, _ in keys) + " | constant |")
    print("|---" * (len(keys) + 3) + "|")
    for k, r in runs:
        o = r["shift_rows"][0]
        cells = " | ".join(f"{100 * o[f]:.2f} %" for _, f in keys)
        print(f"| {k} | {100 * o['absrel_input']:.2f} % | {cells} | {100 * o['absrel_constant']:.2f} % |")


if __name__ == "__main__":
    main()
    fixed_shifts(Path(sys.argv[1] if len(sys.argv) > 1 else "out/demo-disparity/bench-disparity"))

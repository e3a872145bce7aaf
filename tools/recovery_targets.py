#!/usr/bin/env python3
"""The targets of the default recovery (`auto`), read from the reports that
tools/bench-recovery.sh leaves: for each pair of shifted / unshifted (b = 0) runs, the share of
the input's AbsRel the correction removes (target >= 50 %), the AbsRel left on maps that
needed no correction (<= 2 %), the median |vertical FOV error| from 60 degrees (<= 5 deg),
the largest median focal error over the initial FOVs 20-70 (<= 10 %), and the sources whose
shifted maps the correction made worse on average (none).

    python3 tools/recovery_targets.py OUT/bench-recovery
"""
import json
import sys
from pathlib import Path

PAIRS = [
    ("held-out renders", "renders", "renders-b0"),
    ("real frames (7-Scenes, Taskonomy, Ken Burns)", "real", "real-b0"),
    ("validation frames (five sensors)", "validation", "validation-b0"),
]
MAIN = "auto"


def load(d):
    f = Path(d) / "report.json"
    return json.loads(f.read_text()) if f.is_file() else None


def row(rows, key):
    return next(r for r in rows if r["key"] == key)


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/demo/bench-recovery")
    print("| maps | shifted: input -> auto (cut, target >= 50 %) | b = 0: auto (target <= 2 %) | median vFOV error from 60 deg (<= 5) | worst median focal error, FOV 20-70 (<= 10 %) | sources made worse |")
    print("|---|---|---|---|---|---|")
    for label, shifted, unshifted in PAIRS:
        s, z = load(out / shifted), load(out / unshifted)
        if s is None or z is None:
            continue
        o, o0 = s["shift_rows"][0], z["shift_rows"][0]
        cut = 1 - o["absrel_corrected"] / o["absrel_input"]
        fov = row(s["focal_rows"], MAIN)["fov_median"]
        sweep = max(row(w["rows"], MAIN)["rel_median"] for w in s["sweep"] + z["sweep"])
        worse = [r["label"].removeprefix("source ") for r in s.get("source_rows", []) if r["absrel_corrected"] > r["absrel_input"]]
        ok = lambda c: "yes" if c else "NO"
        print(
            f"| {label} | {100 * o['absrel_input']:.2f} % -> {100 * o['absrel_corrected']:.2f} % ({100 * cut:.0f} %, {ok(cut >= 0.5)}) "
            f"| {100 * o0['absrel_corrected']:.2f} % ({ok(o0['absrel_corrected'] <= 0.02)}) | {fov:.2f} ({ok(fov <= 5)}) "
            f"| {100 * sweep:.1f} % ({ok(sweep <= 0.10)}) | {', '.join(worse) or 'none'} |"
        )


if __name__ == "__main__":
    main()

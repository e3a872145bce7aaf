#!/usr/bin/env python3
"""The focal targets of a trained pair, read from the reports tools/bench-focal.sh leaves.

For each pair of shifted / unshifted (b = 0) runs:
- the networks alone (`converge`: focal and shift passes until the focal settles; beside it
  the reference's single round, focal, shift, focal) against the best constant FOV for the same maps: median relative focal error from 60 degrees (target:
  at most half the constant's);
- the default recovery (`auto`): median |vFOV error| from 60 degrees (<= 5 deg) and the
  largest median focal error over the initial FOVs 20-70 (<= 10 %);
- the shift: the share of the input's AbsRel removed (>= 50 %), AbsRel left at b = 0 (<= 2 %),
  and the sources whose shifted maps the correction made worse (none);
- the networks alone split by whether the map's true shift lies within the shift network's
  training range (beyond it the passes see a cloud still bent), and at b = 0;
- the networks alone split by whether their passes settled (a focal pass within the tolerance
  of 1) before the last pass: a settled recovery that is far off is a biased fixed point, an
  unsettled one a chain that wanders; and the median over all maps of a rule that takes the
  single round's answer where the passes did not settle.

    python3 tools/focal_targets.py OUT/bench-focal
"""
import math
import sys
from pathlib import Path

from recovery_targets import load, row

PAIRS = [
    ("validation frames without SUN3D (four sensors)", "validation", "validation-b0"),
    ("held-out real groups (five sensors)", "held-out-real", "held-out-real-b0"),
    ("held-out renders", "renders", "renders-b0"),
]


def method(frame, key):
    return next(m for m in frame["methods"] if m["key"] == key)


def median(xs):
    xs = sorted(xs)
    n = len(xs)
    return float("nan") if n == 0 else (xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2]))


def ok(c):
    return "yes" if c else "NO"


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/demo-real-mix/bench-focal")
    print("| maps | n | networks alone: median focal error | one round (focal, shift, focal) | best constant FOV | ratio (<= 0.5) | auto: median vFOV error (<= 5 deg) | auto: median focal error | worst median focal error of auto, FOV 20-70 (<= 10 %) | shifted: input -> auto (cut >= 50 %) | b = 0: auto (<= 2 %) | sources made worse |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, shifted, unshifted in PAIRS:
        s, z = load(out / shifted), load(out / unshifted)
        if s is None or z is None:
            continue
        net, one, const, auto = (row(s["focal_rows"], k) for k in ("converge", "reference", "constant", "auto"))
        ratio = net["rel_median"] / const["rel_median"]
        sweeps = [row(w["rows"], "auto")["rel_median"] for w in s["sweep"] + z["sweep"]]
        o, o0 = s["shift_rows"][0], z["shift_rows"][0]
        cut = 1 - o["absrel_corrected"] / o["absrel_input"]
        worse = [r["label"].removeprefix("source ") for r in s.get("source_rows", []) if r["absrel_corrected"] > r["absrel_input"]]
        print(
            f"| {label} | {s['frames']} | {100 * net['rel_median']:.1f} % | {100 * one['rel_median']:.1f} % | {100 * const['rel_median']:.1f} % ({s['best_constant_fov']:.1f} deg) "
            f"| {ratio:.2f} ({ok(ratio <= 0.5)}) | {auto['fov_median']:.2f} ({ok(auto['fov_median'] <= 5)}) | {100 * auto['rel_median']:.1f} % "
            + (f"| {100 * max(sweeps):.1f} % ({ok(max(sweeps) <= 0.10)}) " if sweeps else "| - (no sweep) ")
            + f"| {100 * o['absrel_input']:.2f} % -> {100 * o['absrel_corrected']:.2f} % ({100 * cut:.0f} %, {ok(cut >= 0.5)}) "
            f"| {100 * o0['absrel_corrected']:.2f} % ({ok(o0['absrel_corrected'] <= 0.02)}) | {', '.join(worse) or 'none'} |"
        )
    # Per sensor: the networks alone against the constant, from the per-frame results.
    print()
    print("| maps | source | n | networks alone: median focal error | auto | best constant FOV of the set |")
    print("|---|---|---|---|---|---|")
    for label, s, _ in sets(out):
        by = {}
        for f in s["per_frame"]:
            by.setdefault(f["source"], []).append(f)
        best = s["best_constant_fov"]
        for src, frames in sorted(by.items()):
            net = median([method(f, "converge")["focal_rel_error"] for f in frames])
            auto = median([method(f, "auto")["focal_rel_error"] for f in frames])
            const = constant_error(frames, best)
            print(f"| {label} | {src} | {len(frames)} | {100 * net:.1f} % | {100 * auto:.1f} % | {100 * const:.1f} % |")
    # The networks alone by whether the shift network can reach the map's true shift (its
    # outputs are clamped to its training range), and on the maps that need no correction;
    # beside each, the set's best constant FOV on those maps.
    print()
    print("| maps | shift range | networks alone (converged / one round), true T within the range | constant | n | beyond it | constant | n | b = 0 | constant |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, s, z in sets(out):
        if z is None or "shift_range" not in s:
            continue
        lo, hi = s["shift_range"]
        parts = [[f for f in s["per_frame"] if (lo <= f["true_target"] <= hi) == inside] for inside in (True, False)]
        best = s["best_constant_fov"]
        cells = [nets_and_constant(frames, best) + f" | {len(frames)}" for frames in parts] + [nets_and_constant(z["per_frame"], best)]
        print(f"| {label} | [{lo:.2f}, {hi:.2f}] | {' | '.join(cells)} |")
    print()
    print("| maps | networks alone (converged / one round), passes settled | constant | n | not settled | constant | n | all maps: the single round where the passes did not settle |")
    print("|---|---|---|---|---|---|---|---|")
    for label, s, _ in sets(out):
        parts = [[f for f in s["per_frame"] if method(f, "converge")["converged"] == settled] for settled in (True, False)]
        best = s["best_constant_fov"]
        fallback = median([method(f, "converge")["focal_rel_error"] for f in parts[0]] + [method(f, "reference")["focal_rel_error"] for f in parts[1]])
        print(f"| {label} | {' | '.join(nets_and_constant(frames, best) + f' | {len(frames)}' for frames in parts)} | {100 * fallback:.1f} % |")


def sets(out):
    """(label, shifted report, b = 0 report or None) of each set whose shifted run is there."""
    for label, shifted, unshifted in PAIRS:
        s = load(out / shifted)
        if s is not None:
            yield label, s, load(out / unshifted)


def nets_and_constant(frames, best):
    """Table cells: the networks alone (converged / one round) and the constant FOV `best`."""
    if not frames:
        return "- | -"
    conv = median([method(f, "converge")["focal_rel_error"] for f in frames])
    one = median([method(f, "reference")["focal_rel_error"] for f in frames])
    return f"{100 * conv:.1f} / {100 * one:.1f} % | {100 * constant_error(frames, best):.1f} %"


def constant_error(frames, best):
    """The median focal error of the constant FOV `best` on `frames`: f = 0.5 h / tan(fov / 2),
    so the constant's focal over the true one is tan(true / 2) / tan(best / 2)."""
    return median([abs(math.tan(math.radians(f["true_fov_deg"]) / 2) / math.tan(math.radians(best) / 2) - 1) for f in frames])


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Replays rules for the auto recovery's use of the shift network from what `pcmf eval`
recorded per map (`report.json`, `per_frame[].shift_evidence`): the shift network's last
proposal and its spread over views, the plane solver's flatness profile over shifts, and the
scale-aligned AbsRel a correction by any shift on a grid leaves (a correction's AbsRel does not
depend on the focal). Maps whose shift the solver fixed itself, or that the networks did not
see, keep their recorded AbsRel.

The replay changes only the last shift decision; in the recovery, later focal passes see the
shift chosen, so a rule's real figures (through `pcmf eval`) differ a little from these.

    python3 tools/shift_rule.py SHIFTED_REPORT_DIR B0_REPORT_DIR [SHIFTED B0 ...]

For each pair of runs (maps with a shift, the same maps with none), the mean AbsRel of
shifted maps (with the share of the input's removed) and of maps that need no correction.
"""
import json
import sys
from pathlib import Path


def at(profile, t):
    """A profile's value at t, linear between its points; None outside them."""
    if not profile or t < profile[0][0] or t > profile[-1][0]:
        return None
    for (a, fa), (b, fb) in zip(profile, profile[1:]):
        if a <= t <= b:
            return fa if b == a else fa + (t - a) / (b - a) * (fb - fa)
    return profile[-1][1]


def shrink(t, sd):
    return t * t * t / max(t * t + sd * sd, 1e-300)


def veto(t, sd, flat):
    """The shrunk proposal, 0 where the planes are less flat there than as given."""
    t = shrink(t, sd)
    f0, ft = at(flat, 0.0), at(flat, t)
    return 0.0 if f0 is not None and ft is not None and f0 < ft else t


def no_planes(t, sd, flat):
    return shrink(t, sd)


def flattest_at_lowest(flat):
    """Whether the profile's minimum is at its lowest shift (two first shifts may differ in
    their last bits): the planes only get flatter toward the search's bound."""
    lowest = flat[0][0]
    best = min(flat, key=lambda q: q[1])
    return best[0] - lowest <= 1e-9 * (1 + abs(lowest))


def flattest(tie, reach=1.0, judge_at_bound=True):
    """The shift of [0, reach t] that leaves the planes flattest; 0 within `tie` of that.
    With judge_at_bound False, the proposal stands where that 0 is only the end of the
    interval: the planes get flatter still past it, down to the lowest shift searched (the
    default recovery's rule)."""

    def rule(t, sd, flat):
        t = shrink(t, sd)
        u = reach * t
        lo, hi = min(0.0, u), max(0.0, u)
        f0, fu = at(flat, 0.0), at(flat, u)
        if f0 is None or fu is None:
            return t
        best = min([(f, abs(s), s) for s, f in flat if lo <= s <= hi] + [(fu, abs(u), u)])
        if f0 <= (1 + tie) * best[0]:
            return t if not judge_at_bound and flattest_at_lowest(flat) else 0.0
        return best[2]

    return rule


def replay(frames, rule):
    total = 0.0
    for f in frames:
        e = f["shift_evidence"]
        auto = next(m for m in f["methods"] if m["key"] == "auto")
        solver_fixed = auto["shift_by"] == "planes" and auto["target"] != 0.0
        if rule is None or e["network_shift"] is None or auto["shift_by"] not in ("networks", "planes", "networks+planes") or solver_fixed:
            total += auto["absrel"]
            continue
        grid = e["absrel_at"]
        t = min(max(e["network_shift"], grid[0][0]), grid[-1][0])
        t = rule(t, e["network_spread"], e["flatness"])
        total += at(grid, min(max(t, grid[0][0]), grid[-1][0]))
    return 100 * total / len(frames)


RULES = [
    ("as recorded", None),
    ("planes' veto (0 where less flat)", veto),
    ("no judgement by the planes", no_planes),
] + [(f"flattest of [0, t], tie {tie:g}", flattest(tie)) for tie in (0.0, 0.01, 0.02, 0.03, 0.05)] + [
    ("flattest of [0, t], tie 0.02, the proposal where 0 is flattest but the lowest shift flatter still", flattest(0.02, judge_at_bound=False)),
] + [
    (f"flattest of [0, {reach:g} t], tie 0.02", flattest(0.02, reach)) for reach in (0.8, 0.9, 1.1, 1.25, 1.5)
]


def main():
    dirs = sys.argv[1:]
    if not dirs or len(dirs) % 2:
        sys.exit(__doc__)
    for shifted, b0 in zip(dirs[::2], dirs[1::2]):
        s = json.loads((Path(shifted) / "report.json").read_text())["per_frame"]
        z = json.loads((Path(b0) / "report.json").read_text())["per_frame"]
        given = 100 * sum(f["absrel_input"] for f in s) / len(s)
        print(f"### {shifted} (input {given:.2f} %) and {b0}\n")
        print("| rule | shifted maps | b = 0 |")
        print("|---|---|---|")
        for name, rule in RULES:
            a, a0 = replay(s, rule), replay(z, rule)
            print(f"| {name} | {a:.2f} % (-{100 * (1 - a / given):.0f} %) | {a0:.2f} % |")
        print()


if __name__ == "__main__":
    main()

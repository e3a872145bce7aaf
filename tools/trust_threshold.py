#!/usr/bin/env python3
"""Chooses the auto recovery's focal threshold (`--trust-focal`) from pcmf eval reports: for
each threshold, the |vertical FOV error| the rule "the plane solver's focal where its focal
confidence reaches the threshold (and its planes agree), the converged networks' elsewhere"
would give on every map of the reports, per report and pooled (median and mean). The rule is
replayed from each map's recorded errors; the auto recovery itself differs only where the
solver fixes the shift the networks' focal passes then see.

    python3 tools/trust_threshold.py REPORT_DIR...
    e.g. python3 tools/trust_threshold.py out/demo/eval out/demo/bench-recovery/validation out/demo/bench-recovery/validation-b0
"""
import json
import statistics as st
import sys


def method(frame, key):
    return next(m for m in frame["methods"] if m["key"] == key)


def main():
    dirs = sys.argv[1:]
    reports = {d: json.load(open(f"{d}/report.json"))["per_frame"] for d in dirs}
    print("| threshold | " + " | ".join(f"{d}: median / mean" for d in dirs) + " | pooled: median / mean |")
    print("|---|" + "---|" * (len(dirs) + 1))
    for t in [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]:
        cells, pooled = [], []
        for d in dirs:
            errors = [
                method(f, "planes")["fov_error_deg"] if f["solver_focal_confidence"] >= t and method(f, "planes")["converged"] else method(f, "converge")["fov_error_deg"]
                for f in reports[d]
            ]
            pooled += errors
            cells.append(f"{st.median(errors):.2f} / {st.mean(errors):.2f}")
        print(f"| {t:.1f} | " + " | ".join(cells) + f" | {st.median(pooled):.2f} / {st.mean(pooled):.2f} |")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""How much of a store's focal targets the input FOV alone gives away.

A focal sample's cloud is unprojected with a* f*, so it shows the input FOV (its x/z and y/z
span tan(vfov_input / 2)), and tan(vfov_input / 2) = tan(vfov_true / 2) / a*. Over a training
set whose true FOVs are not spread evenly, the input FOV therefore predicts a*; at inference,
from a fixed initial guess, that part of a network's answer is a constant. Printed, on the
store's held-out focal samples (the trainer's validation split), the held-out L1 of:
- the mean predictor (the trainer's baseline);
- the input FOV alone: the median training a* in each of 20 quantile bins of ln tan(vfov_input / 2);
- the best constant FOV: a = tan(c / 2) / tan(vfov_input / 2), c the median true FOV of the
  training samples (what the trainer prints as "constant FOV").
A network's held-out L1 (the trainer's `val_l1`) below the second is what it read of the scene.

    python tools/focal_shortcut.py STORE.zarr     (the project's venv: tools/setup-python.sh)
"""
import sys

import numpy as np
import zarr


def main(path):
    r = zarr.open_group(path, mode="r")
    count = r["focal/count"][:]
    ok = count > 0
    frame = np.where(ok, r["focal/frame"][:], 0)
    target = r["focal/target"][:].astype(np.float64)
    fy_in = r["focal/intrinsics"][:][:, 1].astype(np.float64)
    height = r["frames/size"][:][frame, 1].astype(np.float64)
    split = r["frames/split"][:][frame]
    view = np.where(ok, 0.5 * height / np.where(ok, fy_in, 1.0), 1.0)
    train, held = ok & (split == 0), ok & (split == 1)
    if not train.any() or not held.any():
        raise SystemExit(f"{path}: no focal training or held-out samples")
    fov = lambda t: 2 * np.degrees(np.arctan(t))
    print(f"{path}: {train.sum()} training and {held.sum()} held-out focal samples")
    print(f"  true vFOV of the training samples, 5/50/95 %: {np.percentile(fov(view * target)[train], [5, 50, 95]).round(1)}")
    print(f"  input vFOV of the training samples, 5/50/95 %: {np.percentile(fov(view)[train], [5, 50, 95]).round(1)}")
    print(f"  correlation of a* with ln tan(vfov_input / 2): {np.corrcoef(target[train], np.log(view[train]))[0, 1]:.3f}")
    l1 = lambda pred: float(np.abs(pred - target[held]).mean())
    mean = l1(np.full(held.sum(), target[train].mean()))
    x = np.log(view)
    edges = np.quantile(x[train], np.linspace(0, 1, 21))
    edges[0], edges[-1] = -np.inf, np.inf
    bins_train, bins_held = np.digitize(x[train], edges), np.digitize(x[held], edges)
    med = {b: np.median(target[train][bins_train == b]) for b in np.unique(bins_train)}
    by_fov = l1(np.array([med.get(b, target[train].mean()) for b in bins_held]))
    c = np.median((view * target)[train])
    constant = l1(c / view[held])
    print(f"  held-out L1: mean predictor {mean:.4f}; input FOV alone {by_fov:.4f} (ratio {by_fov / mean:.3f}); best constant FOV ({fov(c):.1f} deg) {constant:.4f} (ratio {constant / mean:.3f})")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    main(sys.argv[1])

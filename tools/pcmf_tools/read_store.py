"""Read a pcm-factory sample store with zarr-python (>= 3.1). Schema: docs/store.md.

As a module (`pip install -e tools/`, or tools/ on PYTHONPATH):
    from pcmf_tools.read_store import open_store, load_sample
    root = open_store("out/default.zarr")
    s = load_sample(root, "shift", 0)   # dict: xyz (N, 3) float32, target, frame_id, ...

As a command (prints one sample, or a summary, as JSON):
    python tools/read_store.py STORE [--task shift|focal] [--sample I]
"""
import argparse
import json
import sys

import numpy as np
import zarr

FORMAT = "pcm-factory-samples"
FORMAT_VERSION = 2


def open_store(path):
    root = zarr.open_group(path, mode="r")
    attrs = dict(root.attrs)
    if attrs.get("format") != FORMAT or attrs.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"not a {FORMAT} v{FORMAT_VERSION} store: {path}")
    return root


def shard_done(root, frame):
    """Whether the shard holding `frame` was completely written."""
    return bool(root["shards/done"][frame // root.attrs["frames_per_shard"]])


def load_sample(root, task, i):
    """Sample i of `task` as a dict, or None for an empty slot (skipped or unbuilt frame)."""
    g = root[task]
    count = int(g["count"][i])
    if count == 0:
        return None
    coords = g["points"][i, :, :count].astype(np.float32)  # (3, N) voxel indices
    origin = g["origin"][i].astype(np.float32)
    vs = np.float32(g["voxel_size"][i])
    xyz = ((coords + origin[:, None]) * vs).T  # (N, 3), normalised-depth units
    frame = int(g["frame"][i])
    return {
        "xyz": np.ascontiguousarray(xyz),
        "target": float(g["target"][i]),
        "draw": float(g["draw"][i]),
        "frame": frame,
        "frame_id": str(root["frames/id"][frame]),
        "intrinsics": [float(x) for x in g["intrinsics"][i]],
        # The window of the source frame the samples were made from (stores of this format
        # built before crops existed have no such array).
        "window": [int(x) for x in root["frames/window"][frame]] if "window" in root["frames"] else None,
        "voxel_size": float(vs),
        "norm": [float(x) for x in g["norm"][i]],
        "before_cap": int(g["before_cap"][i]),
        "dropped": int(g["dropped"][i]),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("--task", default="shift")
    ap.add_argument("--sample", type=int, default=None)
    a = ap.parse_args(argv)
    root = open_store(a.store)
    if a.sample is None:
        counts = root[a.task]["count"][:]
        print(json.dumps({
            "n_frames": root.attrs["n_frames"],
            "samples": int((counts > 0).sum()),
            "points": int(counts.sum()),
            "frames_ok": int((root["frames/status"][:] == 1).sum()),
        }))
        return 0
    s = load_sample(root, a.task, a.sample)
    if s is None:
        print(json.dumps(None))
        return 0
    xyz = s.pop("xyz")
    s["count"] = int(xyz.shape[0])
    s["xyz_sum"] = [float(v) for v in xyz.astype(np.float64).sum(axis=0)]
    s["xyz_first"] = [float(v) for v in xyz[0]]
    s["xyz_last"] = [float(v) for v in xyz[-1]]
    s["shard_done"] = shard_done(root, s["frame"])
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())

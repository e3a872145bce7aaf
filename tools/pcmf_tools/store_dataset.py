"""PyTorch datasets over a pcm-factory sample store (zarr-python), drawing exactly what the
Rust training loader (src/store/loader.rs) draws: the same samples per epoch in the same order, the
same points, roll, mirror and focal redraw, for the same seed.

    import torch
    from pcmf_tools.store_dataset import StoreDataset, EpochBatchSampler, collate
    ds = StoreDataset("out/default.zarr", "shift", points=2048, seed=0, roll_deg=15.0, mirror=True)
    batches = EpochBatchSampler(ds, batch_size=16, seed=0, rank=0, world_size=1)
    loader = torch.utils.data.DataLoader(ds, batch_sampler=batches, num_workers=2, collate_fn=collate)
    for epoch in range(epochs):
        batches.set_epoch(epoch)
        for xyz, target, ids in loader:   # (B, 3, N) float32, (B,) float32, (B,) int64 store ids
            ...

How it matches the Rust loader:
- Every random draw comes from splitmix64 streams keyed by (seed, epoch) for the order and by
  (seed, epoch, sample id) for a sample's points and augmentation (`Stream` here and in
  src/util/seed.rs; the algorithms are written out on src/store/loader.rs's functions).
- `EpochBatchSampler` cuts the shuffled training ids into global batches of `batch_size` as
  `loader::epoch_batches` does (the last partial batch dropped); rank r of W takes the r-th
  contiguous slice of batch_size / W samples of each, so the ranks' slices of step s,
  concatenated in rank order, are the Rust loader's batch s.
- A sample's draw depends only on (seed, epoch, id), so workers, ranks and batch order never
  change it. The sampler yields (epoch, index) pairs, so persistent workers need no epoch
  message; used with another sampler (torch's `DistributedSampler`), the dataset draws with
  `set_epoch`'s epoch, and the order is that sampler's, not the Rust loader's.
- Differences: none in the arrays (the tests compare them bit for bit); the Rust loader reads
  a batch's samples on its own threads, here DataLoader workers do.
"""
import math

import numpy as np
import torch

from .read_store import open_store

MASK = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15
VALIDATION_EPOCH = MASK  # src/train/mod.rs: view v of a held-out sample draws with epoch MAX - v


def splitmix(z):
    """splitmix64's finaliser of z + golden, on a numpy uint64 array (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = z + np.uint64(GOLDEN)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def derive(seed, parts):
    """src/util/seed.rs `derive`: FNV-1a over the parts (each followed by 0xff), then splitmix."""
    h = 0xCBF29CE484222325 ^ ((seed * GOLDEN) & MASK)
    for part in parts:
        for b in bytes(part) + b"\xff":
            h ^= b
            h = (h * 0x100000001B3) & MASK
    return int(splitmix(np.array([h], dtype=np.uint64))[0])


def le64(v):
    return int(v).to_bytes(8, "little")


class Stream:
    """src/util/seed.rs `Stream`: value k is splitmix(base + k * golden)."""

    def __init__(self, seed, parts):
        self.base = np.uint64(derive(seed, parts))

    def at(self, k):
        k = np.asarray(k, dtype=np.uint64)
        with np.errstate(over="ignore"):
            return splitmix(self.base + k * np.uint64(GOLDEN))


def unit(v):
    """The top 53 bits as a uniform draw from [0, 1)."""
    return (np.asarray(v, dtype=np.uint64) >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


def shuffle_ids(ids, stream):
    """src/store/loader.rs `shuffle_ids` (Fisher-Yates; step k swaps item len-1-k)."""
    ids = list(ids)
    n = len(ids)
    if n < 2:
        return ids
    i = np.arange(n - 1, 0, -1)
    j = np.minimum((unit(stream.at(np.arange(n - 1))) * (i + 1).astype(np.float64)).astype(np.int64), i)
    for a, b in zip(i.tolist(), j.tolist()):
        ids[a], ids[b] = ids[b], ids[a]
    return ids


def epoch_batches(ids, batch_size, seed, epoch, shuffle=True, drop_last=True):
    """src/store/loader.rs `epoch_batches`."""
    ids = shuffle_ids(ids, Stream(seed, [b"epoch-order", le64(epoch)])) if shuffle else list(ids)
    out = [ids[i : i + batch_size] for i in range(0, len(ids), max(batch_size, 1))]
    if drop_last and out and len(out[-1]) < batch_size:
        out.pop()
    return out


def draw_points(xyz, n, stream):
    """src/store/loader.rs `draw_points`: xyz (3, count) -> (3, n)."""
    count = xyz.shape[1]
    if count >= n:
        picks = np.argsort(stream.at(np.arange(count)), kind="stable")[:n]
    else:
        extra = n - count
        more = np.minimum((unit(stream.at(np.arange(extra))) * float(count)).astype(np.int64), count - 1)
        every = np.concatenate([np.arange(count), more])
        picks = every[np.argsort(stream.at(extra + np.arange(n)), kind="stable")]
    return xyz[:, picks]


def draw_at(task_config, u, identity=1.0):
    """src/sample/task.rs `TaskConfig::draw_at`: the store's [focal] distribution at quantile u
    (its `identity_share` at `identity`)."""
    share = task_config.get("identity_share", 0.0)
    if share > 0.0:
        if u < share:
            return identity
        return draw_at({**task_config, "identity_share": 0.0}, (u - share) / (1.0 - share), identity)
    lo, hi = task_config["range"]
    if lo == hi:
        return lo
    if task_config["distribution"] == "log-uniform":
        return math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * u)
    return lo + (hi - lo) * u


class StoreDataset(torch.utils.data.Dataset):
    """One task's samples of one split: item i is (xyz (3, points) float32, target, store id)
    of the i-th sample with points, drawn for the current epoch (or the epoch an
    (epoch, i) index names). `split` is "train" or "held-out" (frames/split)."""

    def __init__(self, store, task, points, seed=0, roll_deg=0.0, mirror=False, focal_redraw=False, split="train"):
        self.path, self.task, self.points, self.seed = str(store), task, int(points), int(seed)
        self.roll_deg, self.mirror = float(roll_deg), bool(mirror)
        self.epoch = 0
        root = open_store(self.path)
        g = root[task]
        self.count = g["count"][:].astype(np.int64)
        self.target = g["target"][:].astype(np.float32)
        self.origin = g["origin"][:].astype(np.float32)
        self.voxel_size = g["voxel_size"][:].astype(np.float32)
        frame = g["frame"][:].astype(np.int64)
        frame_split = root["frames/split"][:]
        held = np.zeros(len(frame), dtype=bool)
        ok = frame < len(frame_split)
        held[ok] = frame_split[frame[ok]] == 1
        want = {"train": False, "held-out": True}[split]
        self.ids = np.nonzero((self.count > 0) & (held == want))[0]
        self.focal = None
        if focal_redraw:
            if task != "focal":
                raise ValueError(f"focal_redraw applies to the focal network only (this is {task}): {self.path}")
            self.focal = dict(root.attrs)["config"]["focal"]
        self._points = None  # opened lazily, once per worker process

    def __len__(self):
        return len(self.ids)

    def set_epoch(self, epoch):
        self.epoch = int(epoch)

    def cloud(self, sid):
        """Sample sid's stored points, (3, count) float32 in normalised-depth units."""
        if self._points is None:
            self._points = open_store(self.path)[self.task]["points"]
        n = int(self.count[sid])
        coords = self._points[sid, :, :n].astype(np.float32)
        return (coords + self.origin[sid][:, None]) * self.voxel_size[sid]

    def draw(self, sid, epoch):
        """src/store/loader.rs `draw_sample`: (xyz (3, points), target) of store sample sid."""
        e, i = le64(epoch), le64(sid)
        xyz = draw_points(self.cloud(sid), self.points, Stream(self.seed, [b"points", e, i]))
        aug = Stream(self.seed, [b"augment", e, i])
        if self.roll_deg > 0.0 or self.mirror:
            r = self.roll_deg
            t = math.radians(-r + 2.0 * r * float(unit(aug.at(0)))) if r > 0.0 else 0.0
            flip = np.float32(-1.0 if self.mirror and int(aug.at(1)) >> 63 == 1 else 1.0)
            s, c = np.float32(math.sin(t)), np.float32(math.cos(t))
            x0, y0 = xyz[0].copy(), xyz[1].copy()
            xyz[0] = flip * (c * x0 - s * y0)
            xyz[1] = s * x0 + c * y0
        target = self.target[sid]
        if self.focal is not None:
            t = np.float32(draw_at(self.focal, float(unit(aug.at(2)))))
            xyz[:2] *= np.float32(target / t)
            target = t
        return np.ascontiguousarray(xyz, dtype=np.float32), np.float32(target)

    def __getitem__(self, index):
        epoch, i = index if isinstance(index, tuple) else (self.epoch, index)
        sid = int(self.ids[i])
        xyz, target = self.draw(sid, epoch)
        return torch.from_numpy(xyz), torch.tensor(target), sid


def collate(items):
    xyz, target, ids = zip(*items)
    return torch.stack(xyz), torch.stack(target), torch.tensor(ids, dtype=torch.int64)


class EpochBatchSampler(torch.utils.data.Sampler):
    """The Rust loader's batches for one rank: per epoch, the training ids shuffled with
    (seed, epoch), cut into global batches of batch_size (a final partial one dropped), and
    this rank's contiguous slice of each (batch_size must divide by world_size). Yields lists
    of (epoch, index) pairs; `shuffle=False` keeps store order (evaluation)."""

    def __init__(self, dataset, batch_size, seed=0, rank=0, world_size=1, shuffle=True, drop_last=True):
        if batch_size % world_size:
            raise ValueError(f"batch_size {batch_size} does not divide among {world_size} ranks")
        self.n, self.batch_size, self.seed = len(dataset), batch_size, seed
        self.rank, self.world_size, self.shuffle, self.drop_last = rank, world_size, shuffle, drop_last
        self.epoch = 0

    def set_epoch(self, epoch):
        self.epoch = int(epoch)

    def global_batches(self):
        return epoch_batches(range(self.n), self.batch_size, self.seed, self.epoch, self.shuffle, self.drop_last)

    def __iter__(self):
        per = self.batch_size // self.world_size
        for b in self.global_batches():
            mine = b[self.rank * per : (self.rank + 1) * per] if len(b) == self.batch_size else b[self.rank :: self.world_size]
            yield [(self.epoch, i) for i in mine]

    def __len__(self):
        return len(self.global_batches())


def main(argv=None):
    """Writes the batches of some epochs to a folder (the test suite compares them with the
    Rust loader's): batches.json (store ids and targets per batch) and xyz.f32 (every batch's
    (B, 3, N) points, little-endian float32, one after another)."""
    import argparse
    import json
    import os

    ap = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("out")
    ap.add_argument("--task", default="shift")
    ap.add_argument("--points", type=int, default=256)
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--roll-deg", type=float, default=0.0)
    ap.add_argument("--mirror", action="store_true")
    ap.add_argument("--focal-redraw", action="store_true")
    ap.add_argument("--rank", type=int, default=0)
    ap.add_argument("--world-size", type=int, default=1)
    ap.add_argument("--workers", type=int, default=0)
    a = ap.parse_args(argv)
    ds = StoreDataset(a.store, a.task, a.points, a.seed, a.roll_deg, a.mirror, a.focal_redraw)
    sampler = EpochBatchSampler(ds, a.batch_size, a.seed, a.rank, a.world_size)
    loader = torch.utils.data.DataLoader(ds, batch_sampler=sampler, num_workers=a.workers, collate_fn=collate, persistent_workers=a.workers > 0)
    os.makedirs(a.out, exist_ok=True)
    record = []
    with open(os.path.join(a.out, "xyz.f32"), "wb") as f:
        for epoch in range(a.epochs):
            sampler.set_epoch(epoch)
            for xyz, target, ids in loader:
                f.write(xyz.numpy().astype("<f4").tobytes())
                record.append({"epoch": epoch, "ids": ids.tolist(), "target": target.tolist()})
    with open(os.path.join(a.out, "batches.json"), "w") as f:
        json.dump(record, f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

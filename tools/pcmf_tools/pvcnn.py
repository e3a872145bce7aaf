"""The PCM's PVCNN regressor in plain PyTorch: the same network as pcm-factory's Rust one
(src/model), so a checkpoint trained by `pcmf train` can be used from Python.

    from pcmf_tools.pvcnn import load_checkpoint   # pip install -e tools/
    model, meta = load_checkpoint("runs/shift/best.json")   # eval mode, on CPU
    pred = model(xyz)   # xyz: (B, 3, N) float32 points in normalised-depth units -> (B,)

Command line (used by the test suite and the training benchmark):
    python tools/pvcnn.py check CKPT BATCH.safetensors    max |Python - Rust| on a saved batch
    python tools/pvcnn.py bench --blocks 64,1,32 64,2,16 ... --width W --points N --batch B

Every op is a standard PyTorch op (no CUDA extensions), as in docs/network.md. Unlike the Rust
network, each PVConv computes its own voxel index, as the reference does.
"""
import argparse
import json
import os
import sys
import time

import torch
import torch.nn as nn

NORM_EPS = 1e-8  # src/model/voxel_ops.rs NORM_EPS
MIN_Z = 1e-3  # src/model/pvcnn.rs MIN_Z


DENSE_LIMIT_BYTES = 64 << 20  # src/model/voxel_ops.rs DENSE_LIMIT_BYTES


def trilinear_corners(c, r):
    """Grid coords (B, 3, N) -> the 8 surrounding voxels' flat index and trilinear weight, (B, 8, N)
    each; corner k takes the upper neighbour along axis a when bit a of k is set (clamped to r - 1)."""
    lo = c.floor().clamp(0, r - 1)
    frac = c - lo
    lo = lo.long()
    hi = (lo + 1).clamp_max(r - 1)
    index, weight = [], []
    for k in range(8):
        up = [(k >> a) & 1 for a in range(3)]
        i = [(hi if up[a] else lo)[:, a] for a in range(3)]
        w = [frac[:, a] if up[a] else 1.0 - frac[:, a] for a in range(3)]
        index.append(i[0] * (r * r) + i[1] * r + i[2])
        weight.append(w[0] * w[1] * w[2])
    return torch.stack(index, 1), torch.stack(weight, 1)


def voxel_index(xyz, r):
    """xyz (B, 3, N) -> flat voxel (B, N), count (B, 1, r^3) and the devoxeliser (as the Rust
    VoxelIndex: a dense (B, r^3, N) matrix for r <= 8 when it is small, else gather indices)."""
    with torch.no_grad():
        b, _, n = xyz.shape
        p = xyz - xyz.mean(dim=2, keepdim=True)
        radius = (p * p).sum(dim=1, keepdim=True).sqrt().amax(dim=2, keepdim=True)
        u = p / (radius * 2.0 + NORM_EPS) + 0.5
        c = (u * r).clamp(0, r - 1)
        v = torch.round(c).long()
        flat = v[:, 0] * (r * r) + v[:, 1] * r + v[:, 2]
        ones = torch.ones(b, 1, n, dtype=xyz.dtype, device=xyz.device)
        count = torch.zeros(b, 1, r ** 3, dtype=xyz.dtype, device=xyz.device).scatter_add(2, flat.unsqueeze(1), ones).clamp_min(1.0)
        index, weight = trilinear_corners(c, r)
        if r <= 8 and b * r ** 3 * n * 4 <= DENSE_LIMIT_BYTES:
            devox = ("dense", torch.zeros(b, r ** 3, n, dtype=xyz.dtype, device=xyz.device).scatter_add(1, index, weight))
        else:
            devox = ("gather", index.view(b, 1, 8 * n), weight.unsqueeze(1))
    return flat, count, devox


def avg_voxelize(features, flat, count, r):
    b, c, n = features.shape
    index = flat.unsqueeze(1).expand(b, c, n)
    sums = torch.zeros(b, c, r ** 3, dtype=features.dtype, device=features.device).scatter_add(2, index, features)
    return (sums / count).view(b, c, r, r, r)


def trilinear_devoxelize(voxels, devox):
    """Trilinear interpolation at the points (border padding, as grid_sample with align_corners)."""
    b, c = voxels.shape[:2]
    flat = voxels.reshape(b, c, -1)
    if devox[0] == "dense":
        return torch.bmm(flat, devox[1])
    _, index, weight = devox
    n = weight.shape[3]
    return (flat.gather(2, index.expand(b, c, 8 * n)).view(b, c, 8, n) * weight).sum(2)


class SharedMlp(nn.Module):
    def __init__(self, c_in, c_out):
        super().__init__()
        self.conv = nn.Conv1d(c_in, c_out, 1)
        self.bn = nn.BatchNorm1d(c_out, eps=1e-5)

    def forward(self, x):
        return torch.relu(self.bn(self.conv(x)))


class SqueezeExcitation(nn.Module):
    def __init__(self, c, reduction=8):
        super().__init__()
        self.fc1 = nn.Linear(c, max(c // reduction, 1), bias=False)
        self.fc2 = nn.Linear(max(c // reduction, 1), c, bias=False)

    def forward(self, x):
        w = torch.sigmoid(self.fc2(torch.relu(self.fc1(x.mean(dim=(2, 3, 4))))))
        return x * w.view(x.shape[0], x.shape[1], 1, 1, 1)


class VoxelConv(nn.Module):
    def __init__(self, c_in, c_out, with_se):
        super().__init__()
        self.conv1 = nn.Conv3d(c_in, c_out, 3, padding=1)
        self.bn1 = nn.BatchNorm3d(c_out, eps=1e-4)
        self.conv2 = nn.Conv3d(c_out, c_out, 3, padding=1)
        self.bn2 = nn.BatchNorm3d(c_out, eps=1e-4)
        self.se = SqueezeExcitation(c_out) if with_se else None

    def forward(self, x):
        x = nn.functional.leaky_relu(self.bn1(self.conv1(x)), 0.1)
        x = nn.functional.leaky_relu(self.bn2(self.conv2(x)), 0.1)
        return self.se(x) if self.se is not None else x


class PvConv(nn.Module):
    def __init__(self, c_in, c_out, resolution, with_se):
        super().__init__()
        self.resolution = resolution
        self.voxel = VoxelConv(c_in, c_out, with_se)
        self.point = SharedMlp(c_in, c_out)

    def forward(self, features, xyz):
        r = self.resolution
        flat, count, devox = voxel_index(xyz, r)
        voxels = self.voxel(avg_voxelize(features, flat, count, r))
        return trilinear_devoxelize(voxels, devox) + self.point(features)


class HeadLayer(nn.Module):
    def __init__(self, c_in, c_out):
        super().__init__()
        self.fc = nn.Linear(c_in, c_out)
        self.bn = nn.BatchNorm1d(c_out)

    def forward(self, x):
        return torch.relu(self.bn(self.fc(x)))


def in_channels(task):
    return {"shift": 3, "focal": 5}[task]


def input_features(task, xyz):
    if task == "shift":
        return xyz
    return torch.cat([xyz, xyz[:, :2] / xyz[:, 2:3].clamp_min(MIN_Z)], dim=1)


class Pvcnn(nn.Module):
    """xyz (B, 3, N) -> (B,): the shift D, or the focal network's output (the ratio a, or what
    `focal_ratio` turns into it)."""

    def __init__(self, task, model):
        super().__init__()
        if model.get("normals", 0) or model.get("voxel_normals", 0):
            raise ValueError("model.normals / model.voxel_normals: this module takes xyz only (the normals are `pcmf`'s)")
        self.task = task
        self.max_mean = model["pool"] == "max-mean"
        self.layers = nn.ModuleList()
        c = in_channels(task)
        for out, n, res in model["blocks"]:
            out = max(int(out * model["width"]), 1)
            res = int(res * model["resolution_multiplier"])
            for _ in range(n):
                self.layers.append(PvConv(c, out, max(res, 2), model["squeeze_excitation"]) if res > 0 else SharedMlp(c, out))
                c = out
        width = 2 * c if self.max_mean else c
        self.head = nn.ModuleList()
        for h in model["head"]:
            self.head.append(HeadLayer(width, h))
            width = h
        self.out = nn.Linear(width, 1)

    def forward(self, xyz):
        x = input_features(self.task, xyz)
        for layer in self.layers:
            x = layer(x, xyz) if isinstance(layer, PvConv) else layer(x)
        h = x.amax(dim=2)
        if self.max_mean:
            h = torch.cat([h, x.mean(dim=2)], dim=1)
        for layer in self.head:
            h = layer(h)
        return self.out(h).squeeze(1)


def focal_ratio(model, y, view):
    """The focal ratio a from the network's outputs y (B,) and the views' tan(vfov_input / 2)
    (B,), (height / 2) / fy, by `model["focal_output"]` (docs/network.md): the shift network's
    and a "ratio" network's outputs are the answer itself."""
    kind = model.get("focal_output", "ratio")
    if kind == "ratio":
        return y
    if kind == "log-ratio":
        return torch.exp(y)
    if kind == "true-fov":
        return torch.exp(y) / view
    raise ValueError(f"unknown model.focal_output {kind!r}")


def resolve(path):
    if os.path.isdir(path):
        return os.path.join(path, "best.json")
    if path.endswith(".safetensors"):
        return path[: -len(".safetensors")] + ".json"
    return path


def load_checkpoint(path, device="cpu"):
    """A checkpoint written by `pcmf train` (its JSON, its weights or its folder) -> (model, meta)."""
    from safetensors.torch import load_file

    path = resolve(path)
    with open(path) as f:
        meta = json.load(f)
    if meta.get("format") != "pcm-factory-checkpoint" or meta.get("format_version") != 2:
        raise ValueError(f"not a pcm-factory checkpoint v2 (a v1 checkpoint must be retrained on a rebuilt store): {path}")
    model = Pvcnn(meta["task"], meta["model"])
    state = load_file(os.path.join(os.path.dirname(path), meta["weights"]))
    missing, unexpected = model.load_state_dict(state, strict=False)
    missing = [m for m in missing if not m.endswith("num_batches_tracked")]
    if missing or unexpected:
        raise ValueError(f"checkpoint of another architecture (missing {missing}, unexpected {unexpected}): {path}")
    return model.to(device).eval(), meta


def check(args):
    from safetensors.torch import load_file

    model, _ = load_checkpoint(args.checkpoint)
    batch = load_file(args.batch)
    with torch.no_grad():
        pred = model(batch["xyz"])
    print(f"max_abs_diff {float((pred - batch['pred']).abs().max()):.3e}")


def bench(args):
    """Seconds per SGD step (forward, L1 loss, backward, step) on random clouds."""
    torch.manual_seed(0)
    if args.threads:
        torch.set_num_threads(args.threads)
    blocks = [[int(v) for v in b.split(",")] for b in args.blocks]
    model = Pvcnn("shift", {"blocks": blocks, "width": args.width, "resolution_multiplier": 1.0, "squeeze_excitation": False, "pool": args.pool, "head": [int(h) for h in args.head.split(",") if h]})
    opt = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9, weight_decay=1e-4)
    xyz = torch.rand(args.batch, 3, args.points) * 2.0 + torch.tensor([0.0, 0.0, 0.5]).view(1, 3, 1)
    target = torch.rand(args.batch)
    times = []
    for i in range(args.warmup + args.steps):
        t0 = time.perf_counter()
        loss = (model(xyz) - target).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i >= args.warmup:
            times.append(time.perf_counter() - t0)
    n = sum(p.numel() for p in model.parameters())
    print(json.dumps({"parameters": n, "step_seconds": sorted(times)[len(times) // 2], "all": times}))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check")
    c.add_argument("checkpoint")
    c.add_argument("batch")
    b = sub.add_parser("bench")
    b.add_argument("--blocks", nargs="+", required=True)
    b.add_argument("--width", type=float, default=1.0)
    b.add_argument("--points", type=int, default=4096)
    b.add_argument("--batch", type=int, default=8)
    b.add_argument("--head", default="")
    b.add_argument("--pool", default="max")
    b.add_argument("--steps", type=int, default=3)
    b.add_argument("--warmup", type=int, default=1)
    b.add_argument("--threads", type=int, default=0)
    args = p.parse_args()
    {"check": check, "bench": bench}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())

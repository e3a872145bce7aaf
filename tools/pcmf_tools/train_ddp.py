"""Trains the shift or focal PVCNN in PyTorch, on one or many processes (DDP), from a
pcm-factory store; the checkpoint it writes loads into `pcmf infer`, `pcmf eval` and
`pcmf validate` like one from `pcmf train`.

    # one process
    python tools/train_ddp.py --store out/s.zarr --task shift --out runs/shift
    # 2 processes on this machine (gloo on CPU, nccl on CUDA); on a cluster, torchrun's
    # --nnodes / --rdzv-endpoint as usual
    torchrun --nproc-per-node 2 tools/train_ddp.py --store out/s.zarr --task shift --out runs/shift

The training config is `pcmf train`'s (`--preset` / `--config`, resolved by
`pcmf train --print-config`), and so are its meaning and its defaults: the same network
(tools/pvcnn.py), SGD with momentum and weight decay, learning-rate schedule with warm-up,
L1 loss, augmentations, and per epoch the same global batches as `pcmf train` draws
(tools/store_dataset.py). data.batch_size is the global batch: each of W ranks takes
batch_size / W samples of it. Batch norm is synchronised across ranks (its statistics are
over the global batch), so W processes train the network one process would, up to
floating-point summation order (docs/scaling.md has the measured difference).

Differences from `pcmf train`: no `--resume`, no weight averaging (optim.ema_decay must be 0),
the initial weights are PyTorch's default initialisation from `seed` (not tch's), and the
held-out error is computed on rank 0 with one view per sample.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import time
import tomllib

import numpy as np
import torch
import torch.distributed as dist
import torch.nn as nn

from .pvcnn import Pvcnn
from .read_store import open_store
from .store_dataset import VALIDATION_EPOCH, EpochBatchSampler, StoreDataset, collate


class AllReduceSum(torch.autograd.Function):
    """Sum over ranks; its gradient is the sum of the ranks' gradients."""

    @staticmethod
    def forward(ctx, x):
        x = x.clone()
        dist.all_reduce(x)
        return x

    @staticmethod
    def backward(ctx, g):
        g = g.clone()
        dist.all_reduce(g)
        return g


class DistBatchNorm(nn.modules.batchnorm._BatchNorm):
    """Batch norm whose training statistics are over every rank's batch (gloo and nccl;
    torch's SyncBatchNorm is CUDA-only). Same parameters and buffers as the layer it replaces,
    so state dicts keep their names."""

    def _check_input_dim(self, x):
        pass

    def forward(self, x):
        if not self.training or not dist.is_initialized() or dist.get_world_size() == 1:
            return super().forward(x)
        dims = [0] + list(range(2, x.dim()))
        n = torch.tensor([x.numel() / x.shape[1]], dtype=x.dtype, device=x.device)
        stats = AllReduceSum.apply(torch.cat([x.sum(dims), (x * x).sum(dims), n]))
        c = x.shape[1]
        count = stats[2 * c]
        mean = stats[:c] / count
        var = stats[c : 2 * c] / count - mean * mean
        with torch.no_grad():
            self.num_batches_tracked += 1
            m = self.momentum
            self.running_mean.mul_(1 - m).add_(mean.detach(), alpha=m)
            self.running_var.mul_(1 - m).add_(var.detach() * (count / (count - 1)), alpha=m)
        shape = [1, c] + [1] * (x.dim() - 2)
        y = (x - mean.view(shape)) / torch.sqrt(var.view(shape) + self.eps)
        return y * self.weight.view(shape) + self.bias.view(shape)


def sync_batch_norm(module):
    """Replaces every batch-norm layer by a DistBatchNorm holding the same tensors."""
    for name, child in module.named_children():
        if isinstance(child, nn.modules.batchnorm._BatchNorm):
            bn = DistBatchNorm(child.num_features, child.eps, child.momentum, child.affine, child.track_running_stats)
            bn.load_state_dict(child.state_dict())
            setattr(module, name, bn)
        else:
            sync_batch_norm(child)
    return module


def lr_at(optim, t):
    """src/train/config.rs `lr_at`: the learning rate at fractional epoch t."""
    if optim["schedule"] == "step":
        base = optim["lr"] * optim["gamma"] ** math.floor(t / optim["step_epochs"])
    elif optim["schedule"] == "cosine":
        end = optim["lr"] * optim["gamma"]
        base = end + 0.5 * (optim["lr"] - end) * (1.0 + math.cos(math.pi * min(t / optim["epochs"], 1.0)))
    else:
        base = optim["lr"]
    w = optim["warmup_epochs"]
    return base * (0.1 + 0.9 * t / w) if t < w else base


def train_config(args):
    cmd = [args.pcmf, "train", "--print-config"]
    if args.config:
        cmd += ["--config", args.config]
    elif args.preset:
        cmd += ["--preset", args.preset]
    if args.epochs:
        cmd += ["--epochs", str(args.epochs)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"cannot resolve the training config with {args.pcmf}: {out.stderr.strip()}")
    return tomllib.loads(out.stdout)


def flat_state(model):
    return torch.cat([t.detach().reshape(-1).double() for t in model.state_dict().values()])


def write_json(path, value):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(value, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", required=True)
    ap.add_argument("--task", required=True, choices=["shift", "focal"])
    ap.add_argument("--out", required=True)
    ap.add_argument("--preset")
    ap.add_argument("--config")
    ap.add_argument("--epochs", type=int)
    ap.add_argument("--workers", type=int, default=1, help="DataLoader worker processes per rank")
    ap.add_argument("--threads", type=int, default=0, help="torch threads per rank (default: torch's)")
    ap.add_argument("--pcmf", default=os.environ.get("PCMF_BIN", "pcmf"), help="the pcmf binary that resolves the config")
    ap.add_argument("--check-sync", action="store_true", help="after every step, compare every rank's weights with rank 0's")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"], help="float64: to check that W processes train what one does (rounding apart); checkpoints are float32")
    ap.add_argument("--stop-after-steps", type=int, default=0, help="end training after this many SGD steps (then validate and save as after an epoch)")
    a = ap.parse_args(argv)

    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = torch.device(a.device if a.device != "cuda" else f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}")
    if world > 1:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if a.threads:
        torch.set_num_threads(a.threads)
    dtype = getattr(torch, a.dtype)
    torch.set_default_dtype(dtype)
    cfg = train_config(a)
    if cfg["optim"]["ema_decay"] > 0:
        raise SystemExit("optim.ema_decay > 0: weight averaging is `pcmf train`'s only; set it to 0 here")
    if a.task == "focal" and cfg["model"].get("focal_output", "ratio") != "ratio":
        raise SystemExit(f"model.focal_output = {cfg['model']['focal_output']!r}: only `pcmf train` turns that output into the focal ratio; use \"ratio\" here")
    if cfg["model"].get("voxel_normals", 0) or cfg["model"].get("normals", 0):
        raise SystemExit("model.normals / model.voxel_normals: only `pcmf train` draws the points' normals; set them to 0 here")
    if cfg["optim"].get("loss", "l1") != "l1":
        raise SystemExit(f"optim.loss = {cfg['optim']['loss']!r}: only `pcmf train` has it; use \"l1\" here")
    data, optim = cfg["data"], cfg["optim"]

    root = open_store(a.store)
    attrs = dict(root.attrs)
    train = StoreDataset(a.store, a.task, data["points"], cfg["seed"], data["augment_roll_deg"], data["augment_mirror"], data["augment_focal_redraw"])
    held = StoreDataset(a.store, a.task, data["points"], cfg["seed"], split="held-out")
    if len(train) == 0 or len(held) == 0:
        raise SystemExit(f"store has no {a.task} training or no held-out samples: {a.store}")
    sampler = EpochBatchSampler(train, data["batch_size"], cfg["seed"], rank, world)
    loader = torch.utils.data.DataLoader(train, batch_sampler=sampler, num_workers=a.workers, collate_fn=collate, persistent_workers=a.workers > 0)
    targets = train.target[train.ids].astype(np.float64)
    target_mean = float(targets.mean())

    torch.manual_seed(cfg["seed"])
    net = Pvcnn(a.task, cfg["model"]).to(device)
    if world > 1:
        net = sync_batch_norm(net)
        model = nn.parallel.DistributedDataParallel(net)
    else:
        model = net
    sgd = torch.optim.SGD(net.parameters(), lr=optim["lr"], momentum=optim["momentum"], weight_decay=optim["weight_decay"])
    parameters = sum(p.numel() for p in net.parameters())
    if rank == 0:
        os.makedirs(os.path.join(a.out, "checkpoints"), exist_ok=True)
        print(f"{a.task} network: {parameters} parameters; {len(train)} training / {len(held)} held-out samples; {world} process(es)", file=sys.stderr)

    metrics, best, steps = [], None, 0
    for epoch in range(optim["epochs"]):
        sampler.set_epoch(epoch)
        model.train()
        t0 = time.perf_counter()
        n_batches = len(sampler)
        loss_sum, seen, max_diff, lr = 0.0, 0, 0.0, optim["lr"]
        for i, (xyz, target, _) in enumerate(loader):
            lr = lr_at(optim, epoch + i / n_batches)
            for g in sgd.param_groups:
                g["lr"] = lr
            xyz, target = xyz.to(device, dtype), target.to(device, dtype)
            loss = (model(xyz) - target).abs().mean()
            sgd.zero_grad()
            loss.backward()
            sgd.step()
            l = loss.detach() * len(target)
            if world > 1:
                dist.all_reduce(l)
            if not math.isfinite(float(l)):
                raise SystemExit(f"training diverged at epoch {epoch + 1} batch {i}; lower optim.lr")
            loss_sum += float(l)
            seen += len(target) * world
            if a.check_sync and world > 1:
                mine = flat_state(net)
                ref = mine.clone()
                dist.broadcast(ref, 0)
                d = (mine - ref).abs().max().reshape(1)
                dist.all_reduce(d, op=dist.ReduceOp.MAX)
                max_diff = max(max_diff, float(d))
            steps += 1
            if steps == a.stop_after_steps:
                break
        seconds = time.perf_counter() - t0
        if rank == 0:
            net.eval()
            with torch.no_grad():
                pred, truth = [], []
                for s in range(0, len(held), data["batch_size"]):
                    items = [held[(VALIDATION_EPOCH, i)] for i in range(s, min(s + data["batch_size"], len(held)))]
                    x, t, _ = collate(items)
                    pred.append(net(x.to(device, dtype)).cpu().double())
                    truth.append(t.double())
            pred, truth = torch.cat(pred), torch.cat(truth)
            val_l1 = float((pred - truth).abs().mean())
            baseline = float((truth - target_mean).abs().mean())
            m = {
                "epoch": epoch + 1,
                "train_loss": loss_sum / max(seen, 1),
                "val_l1": val_l1,
                "val_baseline": baseline,
                "val_ratio": val_l1 / baseline,
                "lr": lr,
                "seconds": seconds,
                "samples_per_s": seen / seconds,
            }
            metrics.append(dict(m, processes=world, max_rank_weight_diff=max_diff if a.check_sync else None))
            from safetensors.torch import save_file

            state = {k: v.detach().cpu().float().contiguous() for k, v in net.state_dict().items() if not k.endswith("num_batches_tracked")}
            weights = f"checkpoints/epoch-{epoch + 1:04}.safetensors"
            save_file(state, os.path.join(a.out, weights + ".tmp"))
            os.replace(os.path.join(a.out, weights + ".tmp"), os.path.join(a.out, weights))
            meta = {
                "format": "pcm-factory-checkpoint",
                "format_version": 2,
                "task": a.task,
                "model": cfg["model"],
                "parameters": parameters,
                "train": cfg,
                "store": {
                    "path": a.store,
                    "build_config": attrs.get("config"),
                    "train_samples": len(train),
                    "val_samples": len(held),
                    "target_mean": target_mean,
                    "target_range": [float(targets.min()), float(targets.max())],
                    "contract": attrs.get("contract", {}).get("version", 2),
                },
                "metrics": m,
                "weights": weights,
                "optimizer": None,
            }
            write_json(os.path.join(a.out, f"checkpoints/epoch-{epoch + 1:04}.json"), dict(meta, weights=f"epoch-{epoch + 1:04}.safetensors"))
            if best is None or val_l1 < best["metrics"]["val_l1"]:
                best = meta
                write_json(os.path.join(a.out, "best.json"), meta)
            write_json(os.path.join(a.out, "last.json"), meta)
            with open(os.path.join(a.out, "metrics.jsonl"), "w") as f:
                f.writelines(json.dumps(x) + "\n" for x in metrics)
            print(f"epoch {epoch + 1}/{optim['epochs']}: loss {m['train_loss']:.4f}, held-out L1 {val_l1:.4f} (mean predictor {baseline:.4f}), {m['samples_per_s']:.1f} samples/s", file=sys.stderr)
        if world > 1:
            dist.barrier()
        if steps == a.stop_after_steps:
            break
    if world > 1:
        dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    sys.exit(main())
